<?xml version="1.0"?>
<package format="2">
  <name>tms_db</name>
  <version>0.1.0</version>
  <description>Database of ROS-TMS: entities, their current and past states, tasks and subtasks, in SQLite.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>tms_msg_db</depend>
</package>
