# Both robots fetching at the same time in one room: each at its experiment start pose (paper
# section 4.2), each with an object it can reach from its own approach pose, one user.
# SmartPal V (2002) takes the chipstar (7001) from the brown shelf 6010 (approach (4.90, 1.65, pi));
# KXP (2006) takes the green chipstar (7003) from the near edge of the small table 6003 (approach
# (6.70, 1.90, pi/2)). Both hand over to the user at (6.50, 1.00, pi): whoever comes second finds
# the spot in front of them taken and hands over from beside the first robot. Format:
# sim_worlds/README.md.
description: both robots fetch at once (SmartPal V the shelf chipstar, KXP the table chipstar_green)
world: tms_room
robots:
  smartpal5_1: [5.50, 1.50, pi]
  kxp: [4.70, 0.80, 0.0]
person: [6.50, 1.00, pi]
furniture:
  wagon: [2.00, 2.00, 0.0]
objects:
  chipstar_red: {place: shelf, at: [-0.30, -0.06]}
  # at the near edge, within the Katana's reach from its approach pose (as in kxp_fetch)
  chipstar_green: {place: small_table, at: [-0.10, -0.44]}
