# Experiment 2 of the paper (section 4.2): KXP (2006) fetches the chipstar from the small table
# 6003 (its approach pose is (6.70, 1.90, pi/2)) for the user at (1.25, 3.00, -45 deg).
# SmartPal V is parked out of the way, beside the big sofa.
description: KXP fetches chipstar_red from the small table (paper section 4.2, row 2)
world: tms_room
robots:
  smartpal5_1: [5.40, 3.95, pi/2]
  kxp: [4.70, 0.80, 0.0]
person: [1.25, 3.00, -pi/4]
furniture:
  wagon: [2.00, 2.00, 0.0]
objects:
  # at the near edge, within the Katana's reach from the approach pose
  chipstar_red: {place: small_table, at: [-0.10, -0.44]}
