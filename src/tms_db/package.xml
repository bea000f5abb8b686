<?xml version="1.0"?>
<package format="2">
  <name>tms_db</name>
  <version>0.1.0</version>
  <description>Database of ROS-TMS: entities, their current and past states, tasks and subtasks, and the task-run journal, in SQLite or PostgreSQL.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>tms_msg_db</depend>
  <!-- only for a postgresql:// ~db_url -->
  <exec_depend>python3-psycopg2</exec_depend>
</package>
