<?xml version="1.0"?>
<package format="2">
  <name>tms_ss</name>
  <version>0.1.0</version>
  <description>Sensing system of ROS-TMS: VICON poses (sensor 3001), odometry (3003) and the intelligent cabinet (3002) written into the database.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>tms_msg_db</depend>
  <depend>tms_msg_sim</depend>
</package>
