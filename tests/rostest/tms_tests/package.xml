<?xml version="1.0"?>
<!-- Test-only package: found through ROS_PACKAGE_PATH by tests/test_rostest.py; never built. -->
<package format="2">
  <name>tms_tests</name>
  <version>0.1.0</version>
  <description>rostest files and test nodes of the ROS-TMS workspace.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rostest</exec_depend>
  <exec_depend>tms_bringup</exec_depend>
</package>
