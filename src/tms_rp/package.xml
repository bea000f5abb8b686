<?xml version="1.0"?>
<package format="2">
  <name>tms_rp</name>
  <version>0.1.0</version>
  <description>Robot planning of ROS-TMS: serves rp_cmd (move, grasp, give, ...) per robot id with an occupancy-grid A* planner, goals resolved from the DB, PyBullet IK on each robot's own model, commanding the robot controllers.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>rospy</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>tms_msg_db</depend>
  <depend>tms_msg_rp</depend>
  <depend>tms_msg_rc</depend>
  <depend>tms_msg_sim</depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>tms_db</exec_depend>
</package>
