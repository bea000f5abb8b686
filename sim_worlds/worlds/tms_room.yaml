# The ROS-TMS experiment room (space 5001) of the paper era, for the PyBullet simulator (tms_sim)
# and for robot planning's 2-D map (tms_rp). Format: sim_worlds/README.md.
# Units: metres, radians, kilograms; angles may be written as pi expressions (pi/2, -pi/4).
# Frames: world = the room's corner (0, 0) on the floor, x along the 8.0 m side, z up.
# A furniture frame sits on the floor at the centre of its box, rotated by yaw; its box `size` is
# [sx, sy, sz] along that frame's x, y, z.

room:
  id: 5001
  name: room
  size: [8.0, 4.5]          # inner floor, corner at (0, 0)
  wall_height: 1.0          # low walls: the overview camera sees over them
  wall_thickness: 0.10      # outside the floor area
  floor_rgba: [0.80, 0.78, 0.72, 1.0]
  wall_rgba: [0.93, 0.93, 0.90, 1.0]

furniture:
  - {id: 6001, name: big_sofa, size: [1.80, 0.80, 0.80], x: 6.80, y: 4.10, yaw: 0.0,
     rgba: [0.30, 0.38, 0.45, 1.0], surface: 0.42}
  - {id: 6002, name: mini_sofa, size: [0.60, 0.80, 0.75], x: 7.70, y: 3.00, yaw: 0.0,
     rgba: [0.30, 0.38, 0.45, 1.0], surface: 0.42}
  # deep enough that KXP's Katana reaches a can at its near edge from its approach pose
  # (6.70, 1.90, pi/2)
  # the brown desk of the KXP experiment (paper section 4.2)
  - {id: 6003, name: small_table, size: [0.80, 1.00, 0.45], x: 6.80, y: 3.00, yaw: 0.0,
     rgba: [0.50, 0.32, 0.18, 1.0], surface: 0.45}
  - {id: 6004, name: tv_table, size: [1.20, 0.40, 0.50], x: 6.80, y: 0.20, yaw: pi,
     rgba: [0.25, 0.25, 0.28, 1.0], surface: 0.50}
  # partitions: 0.9 / 0.7 / 0.9 m wide, 1.05 m high, 0.04 m thick; 6007 and 6008 form a wall
  # along x = 4.0 (y 1.40 .. 3.00), 6006 runs along y = 3.008 (x 4.00 .. 4.90)
  - {id: 6006, name: partition1, size: [0.90, 0.04, 1.05], x: 4.45, y: 3.008, yaw: 0.0,
     rgba: [0.70, 0.72, 0.75, 1.0], surface: 1.05}
  - {id: 6007, name: partition2, size: [0.70, 0.04, 1.05], x: 4.00, y: 2.65, yaw: -pi/2,
     rgba: [0.70, 0.72, 0.75, 1.0], surface: 1.05}
  - {id: 6008, name: partition3, size: [0.90, 0.04, 1.05], x: 4.00, y: 1.85, yaw: -pi/2,
     rgba: [0.70, 0.72, 0.75, 1.0], surface: 1.05}
  - {id: 6009, name: bed, size: [2.00, 1.00, 0.50], x: 0.50, y: 1.10, yaw: pi/2,
     rgba: [0.90, 0.90, 0.95, 1.0], surface: 0.50}
  # the brown shelf against partition3, open to +x (its local -y); 0.26 m deep (x 4.02 .. 4.28)
  - {id: 6010, name: shelf, size: [0.90, 0.26, 0.70], x: 4.15, y: 1.95, yaw: pi/2,
     rgba: [0.55, 0.33, 0.16, 1.0], surface: 0.70}
  - {id: 6011, name: big_shelf, size: [1.20, 0.45, 0.80], x: 1.90, y: 4.23, yaw: 0.0,
     rgba: [0.62, 0.45, 0.28, 1.0], surface: 0.80}
  - {id: 6012, name: desk, size: [1.20, 0.60, 0.72], x: 0.72, y: 4.193, yaw: 0.0,
     rgba: [0.50, 0.30, 0.15, 1.0], surface: 0.72}
  - {id: 6013, name: chair_desk, size: [0.45, 0.45, 0.45], x: 0.72, y: 3.90, yaw: 0.0,
     rgba: [0.20, 0.20, 0.22, 1.0], surface: 0.45}
  - {id: 6014, name: table, size: [0.90, 0.70, 0.70], x: 3.50, y: 2.20, yaw: 0.0,
     rgba: [0.85, 0.80, 0.70, 1.0], surface: 0.70}
  - {id: 6015, name: chair_table1, size: [0.45, 0.45, 0.45], x: 3.50, y: 2.70, yaw: pi,
     rgba: [0.20, 0.20, 0.22, 1.0], surface: 0.45}
  - {id: 6016, name: chair_table2, size: [0.45, 0.45, 0.45], x: 3.50, y: 1.70, yaw: 0.0,
     rgba: [0.20, 0.20, 0.22, 1.0], surface: 0.45}
  # movable: a dynamic body (it can be pushed); tracked by VICON
  - {id: 6019, name: wagon, size: [0.50, 0.40, 0.70], x: 2.00, y: 2.00, yaw: 0.0,
     rgba: [0.60, 0.62, 0.66, 1.0], surface: 0.70, static: false, mass: 15.0}
  - {id: 6020, name: sidetable, size: [0.45, 0.45, 0.55], x: 1.30, y: 0.30, yaw: 0.0,
     rgba: [0.62, 0.45, 0.28, 1.0], surface: 0.55}
  - {id: 6021, name: tree1, size: [0.40, 0.40, 1.50], x: 0.40, y: 2.50, yaw: 0.0,
     rgba: [0.20, 0.55, 0.25, 1.0], surface: 1.50}

# Objects stand upright on the furniture the scenario names (`place`, else the default here).
# `at` is the [x, y] position of the object's axis in the furniture's frame.
objects:
  - {id: 7001, name: chipstar_red, shape: cylinder, radius: 0.0375, height: 0.235, mass: 0.10,
     rgba: [0.85, 0.10, 0.10, 1.0], place: shelf, at: [-0.30, -0.06]}
  - {id: 7002, name: chipstar_orange, shape: cylinder, radius: 0.0375, height: 0.235, mass: 0.10,
     rgba: [0.95, 0.55, 0.10, 1.0], place: big_shelf, at: [0.0, -0.15]}
  - {id: 7003, name: chipstar_green, shape: cylinder, radius: 0.0375, height: 0.235, mass: 0.10,
     rgba: [0.15, 0.65, 0.20, 1.0], place: small_table, at: [-0.20, 0.25]}
  - {id: 7004, name: greentea_bottle, shape: cylinder, radius: 0.033, height: 0.205, mass: 0.55,
     rgba: [0.55, 0.80, 0.45, 1.0], place: shelf, at: [0.15, -0.06]}
  - {id: 7006, name: cancoffee, shape: cylinder, radius: 0.0265, height: 0.105, mass: 0.20,
     rgba: [0.35, 0.20, 0.10, 1.0], place: small_table, at: [0.15, 0.25]}

# The user: a static capsule; VICON tracks the smart-glasses marker at head height. `hand` is the
# point (in the person's frame: x forward) where they take a handed-over object, `reach` how far
# from it they can take one.
person:
  id: 1001
  name: person_1
  radius: 0.20
  height: 1.70
  marker_height: 1.60
  hand: [0.30, 0.0, 1.00]
  reach: 0.60
  rgba: [0.95, 0.75, 0.60, 1.0]

# urdf: relative to this file. drive: holonomic (vx, vy, wz: 3 base DOF) or differential
# (vx, wz: 2). max_linear [m/s] and max_angular [rad/s] clamp the commanded twist.
# home: initial joint positions (default 0 = the URDF zero pose).
robots:
  - {name: smartpal5_1, id: 2002, urdf: ../robots/smartpal5.urdf, drive: holonomic,
     max_linear: 0.5, max_angular: 1.0, hands: [r_hand_link, l_hand_link]}
  - {name: kxp, id: 2006, urdf: ../robots/kxp.urdf, drive: differential,
     max_linear: 0.7, max_angular: 1.5, hands: [katana_hand_link]}

# Named cameras for /tms_sim/render (fov: vertical, degrees). `overview` is the default.
cameras:
  overview: {eye: [4.0, -3.2, 5.2], target: [4.0, 2.0, 0.3], fov: 60, width: 640, height: 480}
  top: {eye: [4.0, 2.25, 9.5], target: [4.0, 2.25, 0.0], up: [0, 1, 0], fov: 55, width: 640,
        height: 400}
  shelf: {eye: [5.9, 1.1, 1.7], target: [4.15, 1.95, 0.7], fov: 60, width: 480, height: 360}
  small_table: {eye: [6.8, 1.0, 1.6], target: [6.8, 3.0, 0.45], fov: 60, width: 480,
                height: 360}
  person: {eye: [4.0, 0.6, 1.8], target: [6.5, 1.0, 1.0], fov: 60, width: 480, height: 360}
