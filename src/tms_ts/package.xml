<?xml version="1.0"?>
<package format="2">
  <name>tms_ts</name>
  <version>0.1.0</version>
  <description>Task scheduler of ROS-TMS: RPN task strings to SMACH state machines of rp_cmd ServiceStates.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>tms_msg_db</depend>
  <depend>tms_msg_rp</depend>
  <depend>tms_msg_ts</depend>
</package>
