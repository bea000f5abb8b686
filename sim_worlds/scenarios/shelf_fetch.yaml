# Both robots at their experiment start poses (paper section 4.2) with the chipstar (7001) on the
# brown shelf 6010, where SmartPal V fetches it. KXP cannot: its shelf approach pose overlaps
# SmartPal V's start pose (use `default` for a room where either robot can fetch).
# Format: sim_worlds/README.md.
description: both robots at their start poses, chipstar_red on the shelf (SmartPal V fetches)
world: tms_room
robots:
  smartpal5_1: [5.50, 1.50, pi]
  kxp: [4.70, 0.80, 0.0]
person: [6.50, 1.00, pi]
furniture:
  wagon: [2.00, 2.00, 0.0]
objects:
  chipstar_red: {place: shelf, at: [-0.30, -0.06]}
