<?xml version="1.0"?>
<!-- SmartPal V (Yaskawa) for the ROS-TMS simulation.
     base_link: floor level at the centre of the base, x forward, z up (REP 103/105).
     Overall 0.555 (x) x 0.613 (y) x 1.325 m in the zero pose (arms hanging), 119 kg.
     The omnidirectional base (x, y, yaw: 3 DOF) is moved kinematically by the simulator and has
     no joints here. 18 joints: waist_yaw, waist_pitch, r_arm_j1..7, l_arm_j1..7,
     r_gripper_joint, l_gripper_joint (0 = closed, positive = open, rad).
     Shoulders at 1.10 m; upper arm 0.28 m, forearm 0.26 m, wrist to grasp point 0.12 m.
     r_hand_link / l_hand_link: the grasp point, between the fingers; its x axis points out of
     the hand (approach direction), the fingers close along its y axis.
     Arm joint signs (right arm; the left arm mirrors j2 / j3 / j5 / j7 and the fingers):
     j1 shoulder pitch (negative raises the arm forward), j2 shoulder roll (negative abducts
     the right arm outward), j3 upper-arm yaw, j4 elbow (negative bends forward), j5 forearm
     yaw, j6 wrist pitch, j7 wrist yaw. -->
<robot name="smartpal5">
  <material name="white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="grey"><color rgba="0.45 0.47 0.5 1"/></material>
  <material name="blue"><color rgba="0.15 0.35 0.75 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <!-- omnidirectional base with the waist column -->
  <link name="base_link">
    <inertial><origin xyz="0 0 0.22"/><mass value="76.38"/><inertia ixx="3.98302" ixy="0" ixz="0" iyy="3.55183" iyz="0" izz="4.35235"/></inertial>
    <visual><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.555 0.613 0.36"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.555 0.613 0.36"/></geometry></collision>
    <visual><origin xyz="0.05 0 0.54" rpy="0 0 0"/><geometry><box size="0.26 0.3 0.32"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0.05 0 0.54" rpy="0 0 0"/><geometry><box size="0.26 0.3 0.32"/></geometry></collision>
    <visual><origin xyz="0.2 0.22 0.04" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.03"/></geometry><material name="dark"/></visual>
    <visual><origin xyz="0.2 -0.22 0.04" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.03"/></geometry><material name="dark"/></visual>
    <visual><origin xyz="-0.2 0 0.04" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.03"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="waist_yaw" type="revolute">
    <parent link="base_link"/><child link="waist_link"/>
    <origin xyz="0.05 0 0.7" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="1.57" effort="400" velocity="0.6"/>
  </joint>
  <link name="waist_link">
    <inertial><origin xyz="0 0 0"/><mass value="3"/><inertia ixx="0.01170" ixy="0" ixz="0" iyy="0.01170" iyz="0" izz="0.02160"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.12" length="0.06"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.12" length="0.06"/></geometry></collision>
  </link>
  <joint name="waist_pitch" type="revolute">
    <parent link="waist_link"/><child link="torso_link"/>
    <origin xyz="0 0 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.17" upper="0.79" effort="400" velocity="0.5"/>
  </joint>
  <!-- torso: positive waist_pitch leans it forward -->
  <link name="torso_link">
    <inertial><origin xyz="0 0 0.2"/><mass value="20"/><inertia ixx="0.50733" ixy="0" ixz="0" iyy="0.39733" iyz="0" izz="0.37133"/></inertial>
    <visual><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.28 0.38 0.4"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.28 0.38 0.4"/></geometry></collision>
    <visual><origin xyz="0.14 0 0.2" rpy="0 0 0"/><geometry><box size="0.02 0.3 0.25"/></geometry><material name="blue"/></visual>
  </link>
  <joint name="head_fixed" type="fixed">
    <parent link="torso_link"/><child link="head_link"/>
    <origin xyz="0.02 0 0.4" rpy="0 0 0"/>
  </joint>
  <link name="head_link">
    <inertial><origin xyz="0 0 0.1"/><mass value="3"/><inertia ixx="0.01805" ixy="0" ixz="0" iyy="0.01805" iyz="0" izz="0.01805"/></inertial>
    <visual><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><sphere radius="0.095"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><sphere radius="0.095"/></geometry></collision>
    <visual><origin xyz="0.08 0 0.11" rpy="0 0 0"/><geometry><box size="0.03 0.14 0.05"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="r_arm_j1" type="revolute">
    <parent link="torso_link"/><child link="r_arm_link1"/>
    <origin xyz="0 -0.25 0.37" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="1" effort="100" velocity="1"/>
  </joint>
  <!-- right arm -->
  <link name="r_arm_link1">
    <inertial><origin xyz="0 0 0"/><mass value="1.5"/><inertia ixx="0.00250" ixy="0" ixz="0" iyy="0.00250" iyz="0" izz="0.00250"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
  </link>
  <joint name="r_arm_j2" type="revolute">
    <parent link="r_arm_link1"/><child link="r_arm_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.6" upper="0.3" effort="100" velocity="1"/>
  </joint>
  <link name="r_arm_link2">
    <inertial><origin xyz="0 0 -0.04"/><mass value="1.5"/><inertia ixx="0.00181" ixy="0" ixz="0" iyy="0.00181" iyz="0" izz="0.00202"/></inertial>
    <visual><origin xyz="0 0 -0.05" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.06"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.05" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.06"/></geometry></collision>
  </link>
  <joint name="r_arm_j3" type="revolute">
    <parent link="r_arm_link2"/><child link="r_arm_link3"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="60" velocity="1.2"/>
  </joint>
  <!-- upper arm -->
  <link name="r_arm_link3">
    <inertial><origin xyz="0 0 -0.1"/><mass value="2"/><inertia ixx="0.00768" ixy="0" ixz="0" iyy="0.00768" iyz="0" izz="0.00202"/></inertial>
    <visual><origin xyz="0 0 -0.1" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.17"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.1" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.17"/></geometry></collision>
  </link>
  <joint name="r_arm_j4" type="revolute">
    <parent link="r_arm_link3"/><child link="r_arm_link4"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="0" effort="60" velocity="1.2"/>
  </joint>
  <!-- elbow -->
  <link name="r_arm_link4">
    <inertial><origin xyz="0 0 0"/><mass value="1"/><inertia ixx="0.00107" ixy="0" ixz="0" iyy="0.00107" iyz="0" izz="0.00107"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry></collision>
  </link>
  <joint name="r_arm_j5" type="revolute">
    <parent link="r_arm_link4"/><child link="r_arm_link5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="1.5"/>
  </joint>
  <!-- forearm -->
  <link name="r_arm_link5">
    <inertial><origin xyz="0 0 -0.13"/><mass value="1.2"/><inertia ixx="0.00724" ixy="0" ixz="0" iyy="0.00724" iyz="0" izz="0.00096"/></inertial>
    <visual><origin xyz="0 0 -0.13" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.2"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.13" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.2"/></geometry></collision>
  </link>
  <joint name="r_arm_j6" type="revolute">
    <parent link="r_arm_link5"/><child link="r_arm_link6"/>
    <origin xyz="0 0 -0.26" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="20" velocity="1.5"/>
  </joint>
  <!-- wrist -->
  <link name="r_arm_link6">
    <inertial><origin xyz="0 0 0"/><mass value="0.5"/><inertia ixx="0.00030" ixy="0" ixz="0" iyy="0.00030" iyz="0" izz="0.00030"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.035"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.035"/></geometry></collision>
  </link>
  <joint name="r_arm_j7" type="revolute">
    <parent link="r_arm_link6"/><child link="r_arm_link7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="20" velocity="2"/>
  </joint>
  <!-- palm with the fixed finger -->
  <link name="r_arm_link7">
    <inertial><origin xyz="0 0 -0.06"/><mass value="0.5"/><inertia ixx="0.00083" ixy="0" ixz="0" iyy="0.00057" iyz="0" izz="0.00057"/></inertial>
    <visual><origin xyz="0 0 -0.045" rpy="0 0 0"/><geometry><box size="0.05 0.1 0.05"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 -0.045" rpy="0 0 0"/><geometry><box size="0.05 0.1 0.05"/></geometry></collision>
    <visual><origin xyz="0 0.0475 -0.115" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0.0475 -0.115" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry></collision>
  </link>
  <joint name="r_gripper_joint" type="revolute">
    <parent link="r_arm_link7"/><child link="r_finger_link"/>
    <origin xyz="0 -0.04 -0.07" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="1" effort="5" velocity="1.5"/>
  </joint>
  <!-- moving finger: 0 = closed (0.08 m gap, a 0.075 m can fits), 1.0 rad = wide open -->
  <link name="r_finger_link">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.1"/><inertia ixx="0.00007" ixy="0" ixz="0" iyy="0.00007" iyz="0" izz="0.00001"/></inertial>
    <visual><origin xyz="0 -0.0075 -0.045" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 -0.0075 -0.045" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry></collision>
  </link>
  <joint name="r_arm_hand_fixed" type="fixed">
    <parent link="r_arm_link7"/><child link="r_hand_link"/>
    <origin xyz="0 0 -0.12" rpy="0 1.5708 0"/>
  </joint>
  <!-- grasp point: x out of the hand, fingers close along y -->
  <link name="r_hand_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.00000" ixy="0" ixz="0" iyy="0.00000" iyz="0" izz="0.00000"/></inertial>
  </link>
  <joint name="l_arm_j1" type="revolute">
    <parent link="torso_link"/><child link="l_arm_link1"/>
    <origin xyz="0 0.25 0.37" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="1" effort="100" velocity="1"/>
  </joint>
  <!-- left arm -->
  <link name="l_arm_link1">
    <inertial><origin xyz="0 0 0"/><mass value="1.5"/><inertia ixx="0.00250" ixy="0" ixz="0" iyy="0.00250" iyz="0" izz="0.00250"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
  </link>
  <joint name="l_arm_j2" type="revolute">
    <parent link="l_arm_link1"/><child link="l_arm_link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.3" upper="1.6" effort="100" velocity="1"/>
  </joint>
  <link name="l_arm_link2">
    <inertial><origin xyz="0 0 -0.04"/><mass value="1.5"/><inertia ixx="0.00181" ixy="0" ixz="0" iyy="0.00181" iyz="0" izz="0.00202"/></inertial>
    <visual><origin xyz="0 0 -0.05" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.06"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.05" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.06"/></geometry></collision>
  </link>
  <joint name="l_arm_j3" type="revolute">
    <parent link="l_arm_link2"/><child link="l_arm_link3"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="60" velocity="1.2"/>
  </joint>
  <!-- upper arm -->
  <link name="l_arm_link3">
    <inertial><origin xyz="0 0 -0.1"/><mass value="2"/><inertia ixx="0.00768" ixy="0" ixz="0" iyy="0.00768" iyz="0" izz="0.00202"/></inertial>
    <visual><origin xyz="0 0 -0.1" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.17"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.1" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.17"/></geometry></collision>
  </link>
  <joint name="l_arm_j4" type="revolute">
    <parent link="l_arm_link3"/><child link="l_arm_link4"/>
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.4" upper="0" effort="60" velocity="1.2"/>
  </joint>
  <!-- elbow -->
  <link name="l_arm_link4">
    <inertial><origin xyz="0 0 0"/><mass value="1"/><inertia ixx="0.00107" ixy="0" ixz="0" iyy="0.00107" iyz="0" izz="0.00107"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.045"/></geometry></collision>
  </link>
  <joint name="l_arm_j5" type="revolute">
    <parent link="l_arm_link4"/><child link="l_arm_link5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="1.5"/>
  </joint>
  <!-- forearm -->
  <link name="l_arm_link5">
    <inertial><origin xyz="0 0 -0.13"/><mass value="1.2"/><inertia ixx="0.00724" ixy="0" ixz="0" iyy="0.00724" iyz="0" izz="0.00096"/></inertial>
    <visual><origin xyz="0 0 -0.13" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.2"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 -0.13" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.2"/></geometry></collision>
  </link>
  <joint name="l_arm_j6" type="revolute">
    <parent link="l_arm_link5"/><child link="l_arm_link6"/>
    <origin xyz="0 0 -0.26" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="20" velocity="1.5"/>
  </joint>
  <!-- wrist -->
  <link name="l_arm_link6">
    <inertial><origin xyz="0 0 0"/><mass value="0.5"/><inertia ixx="0.00030" ixy="0" ixz="0" iyy="0.00030" iyz="0" izz="0.00030"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.035"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.035"/></geometry></collision>
  </link>
  <joint name="l_arm_j7" type="revolute">
    <parent link="l_arm_link6"/><child link="l_arm_link7"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="20" velocity="2"/>
  </joint>
  <!-- palm with the fixed finger -->
  <link name="l_arm_link7">
    <inertial><origin xyz="0 0 -0.06"/><mass value="0.5"/><inertia ixx="0.00083" ixy="0" ixz="0" iyy="0.00057" iyz="0" izz="0.00057"/></inertial>
    <visual><origin xyz="0 0 -0.045" rpy="0 0 0"/><geometry><box size="0.05 0.1 0.05"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 -0.045" rpy="0 0 0"/><geometry><box size="0.05 0.1 0.05"/></geometry></collision>
    <visual><origin xyz="0 -0.0475 -0.115" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 -0.0475 -0.115" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry></collision>
  </link>
  <joint name="l_gripper_joint" type="revolute">
    <parent link="l_arm_link7"/><child link="l_finger_link"/>
    <origin xyz="0 0.04 -0.07" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1" effort="5" velocity="1.5"/>
  </joint>
  <!-- moving finger: 0 = closed (0.08 m gap, a 0.075 m can fits), 1.0 rad = wide open -->
  <link name="l_finger_link">
    <inertial><origin xyz="0 0 -0.045"/><mass value="0.1"/><inertia ixx="0.00007" ixy="0" ixz="0" iyy="0.00007" iyz="0" izz="0.00001"/></inertial>
    <visual><origin xyz="0 0.0075 -0.045" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0.0075 -0.045" rpy="0 0 0"/><geometry><box size="0.03 0.015 0.09"/></geometry></collision>
  </link>
  <joint name="l_arm_hand_fixed" type="fixed">
    <parent link="l_arm_link7"/><child link="l_hand_link"/>
    <origin xyz="0 0 -0.12" rpy="0 1.5708 0"/>
  </joint>
  <!-- grasp point: x out of the hand, fingers close along y -->
  <link name="l_hand_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/><inertia ixx="0.00000" ixy="0" ixz="0" iyy="0.00000" iyz="0" izz="0.00000"/></inertial>
  </link>
</robot>
