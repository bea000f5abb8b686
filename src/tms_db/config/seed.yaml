# Seed of the ROS-TMS database (tms_db): the ID table and the initial states of the paper-era world.
# Units: metres and radians.
#
# FORMAT
#   Top-level keys are entity types, each a list of rows:
#     person (1xxx)  robot (2xxx)  sensor (3xxx)  structure (4xxx)  space (5xxx)
#     furniture (6xxx)  object (7xxx)  task (8xxx)  subtask (9xxx)
#   A row is a mapping of Tmsdb field names (id, name, x, y, z, rr, rp, ry, offset_x, offset_y,
#   offset_z, joint, weight, rfid, etcdata, place, extfile, sensor, probability, state, task, note,
#   tag). `id` and `name` are required; the id must lie in its section's range; `type` is implied
#   by the section. Two convenience keys:
#     aliases:  [spoken, names]       -> stored in `note` as "spoken;names" (any language,
#                                        matched case-insensitively by name queries)
#     approach: {robot: [x, y, yaw]}  -> stored in `etcdata` as "robot;x,y,yaw;robot2;x,y,yaw"
#   and two for the robot selection and the subtask waits of the task scheduler:
#     capabilities: [9001, 9002]      -> (robots) `etcdata` "capabilities;9001,9002": the subtask
#                                        ids the robot can do (a robot without it declares none)
#     deadline: 180                   -> (subtasks) `etcdata` "deadline;180": how long one subtask
#                                        of this type may run, in seconds of ROS time
#   etcdata is a list of key;value pairs: these keys may be combined in one row, or the etcdata
#   written out directly instead (it is checked the same way).
#   Angles (and any number) may be written as pi expressions: pi, -pi/2, 3*pi/4.
#   A row that gives any of x, y, z, rr, rp, ry, place, state also seeds the current state
#   (sensor 0 unless the row gives `sensor`) -- but only if that id has no current state yet.
#
# ADDING A TASK: add a row under `task:` with a free id 8006..8999, a name, the subtask string in
#   Reverse Polish Notation in `etcdata` (subtask blocks such as 9001$oid, `+` series,
#   `|` parallel; a single block is written "9001$oid +") and, optionally, aliases:
#     - {id: 8006, name: bring_tea, etcdata: "9001$oid 9002$oid + 9003$uid +", aliases: [tea]}
#   Then restart tms_db_manager (the ID table is re-synchronised from this file on every start).
#
# SEEDING POLICY: on every start each row here is upserted into the ID table by id (this file
#   wins for the ids it lists; definitions added by DB writes and not listed here are kept). The
#   current state is seeded only for ids without one, so a restart keeps the latest poses.

space:
  - {id: 5001, name: room, x: 4.0, y: 2.25, etcdata: "size;8.0,4.5",
     aliases: [experiment room, 部屋]}          # 8.0 m x 4.5 m, corner at (0, 0)

sensor:
  - {id: 3001, name: vicon, aliases: [VICON]}
  - {id: 3002, name: ic, aliases: [intelligent cabinet, intelligent_cabinet]}
  - {id: 3003, name: odometry}
  - {id: 3005, name: fake_sensor, aliases: [fake sensor, simulation]}

person:
  # start pose of the SmartPalV experiment (paper section 4.2); the scenario overwrites it
  - {id: 1001, name: person_1, x: 6.50, y: 1.00, ry: pi, place: 5001,
     aliases: [me, I, user, 私, わたし, 僕]}

robot:
  # start poses of the two experiments (paper section 4.2); the scenario overwrites them
  # capabilities: move, grasp, give, random_move, sensing (neither opens nor closes doors)
  - {id: 2002, name: smartpal5_1, x: 5.50, y: 1.50, ry: pi, place: 5001,
     capabilities: [9001, 9002, 9003, 9006, 9007],
     aliases: [SmartPalV, SmartPal V, SmartPal, スマートパル]}
  - {id: 2006, name: kxp, x: 4.70, y: 0.80, ry: 0.0, place: 5001,
     capabilities: [9001, 9002, 9003, 9006, 9007],
     aliases: [KXP, ケーエックスピー]}

furniture:
  - {id: 6001, name: big_sofa, x: 6.80, y: 4.10, place: 5001, aliases: [big sofa, ソファ]}
  - {id: 6002, name: mini_sofa, x: 7.70, y: 3.00, place: 5001, aliases: [mini sofa]}
  - id: 6003
    name: small_table
    x: 6.80
    y: 3.00
    place: 5001
    # kxp's pose is the original DB's; smartpal5_1's is ours (the default scenario lets either fetch)
    approach: {kxp: [6.70, 1.90, pi/2], smartpal5_1: [6.50, 2.08, pi/2]}
    aliases: [small table, 小さいテーブル]
  - {id: 6004, name: tv_table, x: 6.80, y: 0.20, ry: pi, place: 5001, aliases: [tv table]}
  # partitions: 1050 x 900, 1050 x 700, 1050 x 900 mm
  - {id: 6006, name: partition1, x: 4.45, y: 3.008, place: 5001}
  - {id: 6007, name: partition2, x: 4.00, y: 2.65, ry: -pi/2, place: 5001}
  - {id: 6008, name: partition3, x: 4.00, y: 1.85, ry: -pi/2, place: 5001}
  - {id: 6009, name: bed, x: 0.50, y: 1.10, ry: pi/2, place: 5001, aliases: [ベッド]}
  - id: 6010
    name: shelf
    x: 4.15
    y: 1.95
    ry: pi/2
    place: 5001
    approach: {smartpal5_1: [4.90, 1.65, pi], kxp: [5.16, 1.883, pi]}
    aliases: [shelf, 棚]
  - id: 6011
    name: big_shelf
    x: 1.90
    y: 4.23
    place: 5001
    approach: {smartpal5_1: [1.90, 3.40, pi/2], kxp: [2.10, 3.30, pi/2]}
    aliases: [big shelf, 大きい棚]
  - {id: 6012, name: desk, x: 0.72, y: 4.193, place: 5001, aliases: [机]}
  - {id: 6013, name: chair_desk, x: 0.72, y: 3.90, place: 5001}
  - {id: 6014, name: table, x: 3.50, y: 2.20, place: 5001, aliases: [テーブル]}
  - {id: 6015, name: chair_table1, x: 3.50, y: 2.70, ry: pi, place: 5001}
  - {id: 6016, name: chair_table2, x: 3.50, y: 1.70, place: 5001}
  - {id: 6019, name: wagon, x: 2.00, y: 2.00, place: 5001, aliases: [ワゴン]}   # tracked by VICON
  - {id: 6020, name: sidetable, x: 1.30, y: 0.30, place: 5001, aliases: [side table]}
  - {id: 6021, name: tree1, x: 0.40, y: 2.50, place: 5001}

object:
  # state 1 = present (2 = grasped, then place = the robot id); place = the furniture holding it
  - {id: 7001, name: chipstar_red, x: 4.25, y: 1.65, z: 0.80, place: 6010, state: 1,
     tag: "snack;red", aliases: [chipstar, chipstar red, チップスター, チップスター赤]}
  - {id: 7002, name: chipstar_orange, x: 1.90, y: 4.05, z: 0.90, place: 6011, state: 1,
     tag: "snack;orange", aliases: [chipstar orange, チップスターオレンジ]}
  - {id: 7003, name: chipstar_green, x: 6.70, y: 2.75, z: 0.45, place: 6003, state: 1,
     tag: "snack;green", aliases: [chipstar green, チップスター緑]}
  - {id: 7004, name: greentea_bottle, x: 4.25, y: 2.10, z: 0.80, place: 6010, state: 1,
     tag: "drink;tea", aliases: [green tea, greentea, お茶, 緑茶]}
  - {id: 7006, name: cancoffee, x: 6.90, y: 2.80, z: 0.45, place: 6003, state: 1,
     tag: "drink;coffee", aliases: [can coffee, coffee, 缶コーヒー, コーヒー]}

task:
  # etcdata: the subtask string (Reverse Polish Notation; placeholders oid uid pid rid)
  - {id: 8001, name: get_object, etcdata: "9001$oid 9002$oid + 9003$uid +",
     aliases: [bring, fetch, get, 持ってきて, 取ってきて, とってきて]}
  - {id: 8002, name: patrol, etcdata: "9001$rid 9006$oid 9007$oid | +", aliases: [patrol, 巡回]}
  - {id: 8003, name: test_task, etcdata: "9006$oid 9007$oid |"}
  - {id: 8004, name: generate_script_test,
     etcdata: "9001$-1$5.5$2.0$-1.5708 9001$-1$2.0$3.0$1.5708 + 9001$-1$5.5$2.0$-1.5708 +"}
  - {id: 8005, name: simple_task, etcdata: "9001$oid +", aliases: [go to, move to, 行って]}

subtask:
  # deadline: seconds (ROS time) one subtask of this type may run; a request may override it
  - {id: 9001, name: move, deadline: 180}
  - {id: 9002, name: grasp, deadline: 90}
  - {id: 9003, name: give, deadline: 120}
  - {id: 9004, name: open, deadline: 60}
  - {id: 9005, name: close, deadline: 60}
  - {id: 9006, name: random_move, deadline: 90}
  - {id: 9007, name: sensing, deadline: 15}
