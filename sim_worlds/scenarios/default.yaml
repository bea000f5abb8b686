# Both robots in the room at once, each at its experiment's start pose (paper section 4.2), so
# either can be asked to fetch. The chipstar (7001) stands at the near edge of the brown desk
# (small_table 6003), which both robots reach from their approach poses; the user stands where
# the SmartPal V experiment had them. Format: sim_worlds/README.md.
description: both robots at their start poses, chipstar_red on the small table
world: tms_room
robots:
  smartpal5_1: [5.50, 1.50, pi]
  kxp: [4.70, 0.80, 0.0]
person: [6.50, 1.00, pi]
furniture:
  wagon: [2.00, 2.00, 0.0]
objects:
  chipstar_red: {place: small_table, at: [-0.10, -0.44]}
