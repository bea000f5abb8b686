<?xml version="1.0"?>
<package format="2">
  <name>tms_rc</name>
  <version>0.1.0</version>
  <description>Robot controllers of ROS-TMS (SmartPal V, KXP) commanding the simulator bridge: closed-loop base motion on odometry, joint moves, stop/pause/resume.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>tms_msg_rc</depend>
  <depend>tms_msg_sim</depend>
  <exec_depend>tms_sim</exec_depend>  <!-- base_controller reads the scenario -->
</package>
