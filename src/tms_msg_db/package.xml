<?xml version="1.0"?>
<package format="2">
  <name>tms_msg_db</name>
  <version>0.1.0</version>
  <description>Database interfaces of ROS-TMS: Tmsdb, TmsdbStamped, TmsdbGetData, TmsdbResetState, WorldState, the journal.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <build_depend>message_generation</build_depend>
  <exec_depend>message_runtime</exec_depend>
  <depend>std_msgs</depend>
</package>
