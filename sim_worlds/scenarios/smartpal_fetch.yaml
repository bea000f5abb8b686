# Experiment 1 of the paper (section 4.2): SmartPal V (2002) fetches the chipstar from the brown
# shelf 6010 for the user at (6.50, 1.00, 180 deg). KXP is parked out of the way, near the bed.
description: SmartPal V fetches chipstar_red from the shelf (paper section 4.2, row 1)
world: tms_room
robots:
  smartpal5_1: [5.50, 1.50, pi]
  kxp: [2.60, 0.70, 0.0]
person: [6.50, 1.00, pi]
furniture:
  wagon: [2.00, 2.00, 0.0]
objects:
  chipstar_red: {place: shelf, at: [-0.30, -0.06]}
