<?xml version="1.0"?>
<!-- KXP (Kyushu Univ.) for the ROS-TMS simulation: a Katana 6M arm on a Pioneer 3-AT
     whose rear wheels were replaced by casters, so it turns in place.
     base_link: floor level at the centre between the drive wheels, x forward, z up.
     Overall 0.500 (x) x 0.600 (y) x 0.960 m in the zero pose (arm folded back over the deck),
     17 kg. The differential base (forward, yaw: 2 DOF) is moved kinematically by the simulator
     and has no joints here. 6 joints: katana_j1..katana_j5, katana_gripper_joint (0 = closed,
     positive = open, rad).
     Katana mounted on the deck at 0.40 m, 0.17 m ahead of the base centre; j2 (shoulder) at
     0.60 m; upper arm 0.19 m, forearm 0.139 m, wrist 0.147 m, j5 to grasp point 0.10 m
     (0.576 m reach from the shoulder).
     Zero pose: upper arm and forearm vertical, wrist pointing backward. katana_j2 and
     katana_j3 positive lean forward; katana_j4 = pi/2 makes the wrist straight up, pi points it
     forward; katana_j5 rolls the gripper.
     katana_hand_link: the grasp point between the fingers; its x axis points out of the hand
     (approach direction), the fingers close along its y axis. -->
<robot name="kxp">
  <material name="red"><color rgba="0.75 0.12 0.1 1"/></material>
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="silver"><color rgba="0.7 0.72 0.75 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>
  <!-- Pioneer 3-AT body, deck, drive wheels and casters -->
  <link name="base_link">
    <inertial><origin xyz="0 0 0.22"/><mass value="12.49"/><inertia ixx="0.26021" ixy="0" ixz="0" iyy="0.35388" iyz="0" izz="0.42674"/></inertial>
    <visual><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.5 0.4 0.18"/></geometry><material name="red"/></visual>
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.5 0.4 0.18"/></geometry></collision>
    <visual><origin xyz="0 0 0.345" rpy="0 0 0"/><geometry><box size="0.4 0.36 0.11"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0 0.345" rpy="0 0 0"/><geometry><box size="0.4 0.36 0.11"/></geometry></collision>
    <visual><origin xyz="0 0.255 0.11" rpy="1.5708 0 0"/><geometry><cylinder radius="0.11" length="0.09"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0.255 0.11" rpy="1.5708 0 0"/><geometry><cylinder radius="0.11" length="0.09"/></geometry></collision>
    <visual><origin xyz="0 -0.255 0.11" rpy="1.5708 0 0"/><geometry><cylinder radius="0.11" length="0.09"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 -0.255 0.11" rpy="1.5708 0 0"/><geometry><cylinder radius="0.11" length="0.09"/></geometry></collision>
    <visual><origin xyz="0.19 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="silver"/></visual>
    <collision><origin xyz="0.19 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <visual><origin xyz="-0.19 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="silver"/></visual>
    <collision><origin xyz="-0.19 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <joint name="katana_j1" type="revolute">
    <parent link="base_link"/><child link="katana_link1"/>
    <origin xyz="0.17 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96" upper="2.96" effort="20" velocity="1"/>
  </joint>
  <!-- Katana base (j1 yaw) -->
  <link name="katana_link1">
    <inertial><origin xyz="0 0 0.1"/><mass value="1.5"/><inertia ixx="0.00635" ixy="0" ixz="0" iyy="0.00635" iyz="0" izz="0.00270"/></inertial>
    <visual><origin xyz="0 0 0.085" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.17"/></geometry><material name="silver"/></visual>
    <collision><origin xyz="0 0 0.085" rpy="0 0 0"/><geometry><cylinder radius="0.06" length="0.17"/></geometry></collision>
  </link>
  <joint name="katana_j2" type="revolute">
    <parent link="katana_link1"/><child link="katana_link2"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.52" upper="2" effort="20" velocity="1"/>
  </joint>
  <!-- upper arm -->
  <link name="katana_link2">
    <inertial><origin xyz="0 0 0.095"/><mass value="1"/><inertia ixx="0.00331" ixy="0" ixz="0" iyy="0.00322" iyz="0" izz="0.00051"/></inertial>
    <visual><origin xyz="0 0 0.095" rpy="0 0 0"/><geometry><box size="0.05 0.06 0.15"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="0 0 0.095" rpy="0 0 0"/><geometry><box size="0.05 0.06 0.15"/></geometry></collision>
  </link>
  <joint name="katana_j3" type="revolute">
    <parent link="katana_link2"/><child link="katana_link3"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="2.1" effort="15" velocity="1"/>
  </joint>
  <!-- forearm -->
  <link name="katana_link3">
    <inertial><origin xyz="0 0 0.07"/><mass value="0.7"/><inertia ixx="0.00128" ixy="0" ixz="0" iyy="0.00128" iyz="0" izz="0.00031"/></inertial>
    <visual><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><cylinder radius="0.03" length="0.1"/></geometry><material name="silver"/></visual>
    <collision><origin xyz="0 0 0.07" rpy="0 0 0"/><geometry><cylinder radius="0.03" length="0.1"/></geometry></collision>
  </link>
  <joint name="katana_j4" type="revolute">
    <parent link="katana_link3"/><child link="katana_link4"/>
    <origin xyz="0 0 0.139" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.35" upper="3.65" effort="8" velocity="1.5"/>
  </joint>
  <!-- wrist: points backward (-x) in the zero pose -->
  <link name="katana_link4">
    <inertial><origin xyz="-0.07 0 0"/><mass value="0.6"/><inertia ixx="0.00036" ixy="0" ixz="0" iyy="0.00126" iyz="0" izz="0.00126"/></inertial>
    <visual><origin xyz="-0.075 0 0" rpy="0 0 0"/><geometry><box size="0.12 0.062 0.062"/></geometry><material name="orange"/></visual>
    <collision><origin xyz="-0.075 0 0" rpy="0 0 0"/><geometry><box size="0.12 0.062 0.062"/></geometry></collision>
  </link>
  <joint name="katana_j5" type="revolute">
    <parent link="katana_link4"/><child link="katana_link5"/>
    <origin xyz="-0.147 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-2.96" upper="2.96" effort="5" velocity="1.5"/>
  </joint>
  <!-- gripper body with the fixed finger -->
  <link name="katana_link5">
    <inertial><origin xyz="-0.04 0 0"/><mass value="0.6"/><inertia ixx="0.00055" ixy="0" ixz="0" iyy="0.00037" iyz="0" izz="0.00082"/></inertial>
    <visual><origin xyz="-0.02 0 0" rpy="0 0 0"/><geometry><box size="0.04 0.1 0.03"/></geometry><material name="silver"/></visual>
    <collision><origin xyz="-0.02 0 0" rpy="0 0 0"/><geometry><box size="0.04 0.1 0.03"/></geometry></collision>
    <visual><origin xyz="-0.085 -0.0475 0" rpy="0 0 0"/><geometry><box size="0.09 0.015 0.03"/></geometry><material name="black"/></visual>
    <collision><origin xyz="-0.085 -0.0475 0" rpy="0 0 0"/><geometry><box size="0.09 0.015 0.03"/></geometry></collision>
  </link>
  <joint name="katana_gripper_joint" type="revolute">
    <parent link="katana_link5"/><child link="katana_finger_link"/>
    <origin xyz="-0.04 0.04 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="1" effort="2" velocity="1"/>
  </joint>
  <!-- moving finger: 0 = closed (0.08 m gap), 1.0 rad = wide open -->
  <link name="katana_finger_link">
    <inertial><origin xyz="-0.045 0 0"/><mass value="0.1"/><inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00007" iyz="0" izz="0.00007"/></inertial>
    <visual><origin xyz="-0.045 0.0075 0" rpy="0 0 0"/><geometry><box size="0.09 0.015 0.03"/></geometry><material name="black"/></visual>
    <collision><origin xyz="-0.045 0.0075 0" rpy="0 0 0"/><geometry><box size="0.09 0.015 0.03"/></geometry></collision>
  </link>
  <joint name="katana_hand_fixed" type="fixed">
    <parent link="katana_link5"/><child link="katana_hand_link"/>
    <origin xyz="-0.1 0 0" rpy="0 0 3.1416"/>
  </joint>
  <!-- grasp point: x out of the hand, fingers close along y -->
  <link name="katana_hand_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.00000" ixy="0" ixz="0" iyy="0.00000" iyz="0" izz="0.00000"/></inertial>
  </link>
</robot>
