<?xml version="1.0"?>
<!-- A generic mobile base for the fleet scenarios (ROS-TMS simulation): a square differential
     base with casters, no arm. base_link: floor level at the centre between the drive wheels,
     x forward, z up. Overall 0.450 (x) x 0.450 (y) x 0.420 m, 20 kg. The base (forward, yaw:
     2 DOF) is moved kinematically by the simulator and has no joints here; the one fixed link
     (a range sensor on the top) gives the tf tree a child frame.
     top_link: the sensor's frame, on top of the body at the centre. -->
<robot name="base">
  <material name="blue"><color rgba="0.15 0.35 0.75 1"/></material>
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="yellow"><color rgba="0.95 0.80 0.15 1"/></material>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.18"/><mass value="19.5"/><inertia ixx="0.40" ixy="0" ixz="0" iyy="0.40" iyz="0" izz="0.66"/></inertial>
    <!-- the body: 0.45 x 0.45, from 0.04 to 0.36 m -->
    <visual><origin xyz="0 0 0.20" rpy="0 0 0"/><geometry><box size="0.45 0.45 0.32"/></geometry><material name="blue"/></visual>
    <collision><origin xyz="0 0 0.20" rpy="0 0 0"/><geometry><box size="0.45 0.45 0.32"/></geometry></collision>
    <!-- drive wheels (inside the footprint) and a front marker -->
    <visual><origin xyz="0 0.17 0.08" rpy="1.5708 0 0"/><geometry><cylinder radius="0.08" length="0.04"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0 -0.17 0.08" rpy="1.5708 0 0"/><geometry><cylinder radius="0.08" length="0.04"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0.20 0 0.37" rpy="0 0 0"/><geometry><box size="0.04 0.20 0.02"/></geometry><material name="yellow"/></visual>
  </link>
  <joint name="top_joint" type="fixed">
    <parent link="base_link"/><child link="top_link"/>
    <origin xyz="0 0 0.36" rpy="0 0 0"/>
  </joint>
  <link name="top_link">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.5"/><inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/></inertial>
    <visual><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.06"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><cylinder radius="0.05" length="0.06"/></geometry></collision>
  </link>
</robot>
