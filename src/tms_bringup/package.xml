<?xml version="1.0"?>
<package format="2">
  <name>tms_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of ROS-TMS: launch files and a Python bringup.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>roslaunch</depend>
  <depend>tms_db</depend>
  <depend>tms_ts</depend>
  <depend>tms_ur</depend>
  <exec_depend>rosbag</exec_depend>
  <exec_depend>tms_sim</exec_depend>
  <exec_depend>tms_ss</exec_depend>
  <exec_depend>rviz</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tms_msg_ts</exec_depend>
  <exec_depend>tms_msg_sim</exec_depend>
</package>
