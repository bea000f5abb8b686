<?xml version="1.0"?>
<package format="2">
  <name>tms_sim</name>
  <version>0.1.0</version>
  <description>Simulator bridge of ROS-TMS: a headless PyBullet room with SmartPal V and KXP, publishing clock, odometry, joint states, tf and VICON-like poses.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>tf2_msgs</depend>
  <depend>tms_msg_sim</depend>
  <depend>tms_msg_ts</depend>
  <!-- the room's state into the DB at start: tms_db's client and messages, tms_ss's records -->
  <exec_depend>tms_msg_db</exec_depend>
  <exec_depend>tms_db</exec_depend>
  <exec_depend>tms_ss</exec_depend>
</package>
