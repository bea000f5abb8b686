<?xml version="1.0"?>
<package format="2">
  <name>tms_ur</name>
  <version>0.1.0</version>
  <description>User request of ROS-TMS: command-line and plain-text task requests.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>tms_msg_db</depend>
  <depend>tms_msg_ts</depend>
  <!-- tms_db.client (names, the journal), tms_db.links (bounded XML-RPC), tms_ts.clocks -->
  <exec_depend>tms_db</exec_depend>
  <exec_depend>tms_ts</exec_depend>
</package>
