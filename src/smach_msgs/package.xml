<?xml version="1.0"?>
<package format="2">
  <name>smach_msgs</name>
  <version>0.1.0</version>
  <description>The smach_viewer introspection messages, with definitions identical to upstream
    smach_msgs (same md5 sums), so that a real smach_viewer can watch tms_ts. Upstream is not
    packaged for this platform.</description>
  <maintainer email="tms@example.org">ROS-TMS task management team</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
  <build_depend>message_generation</build_depend>
  <exec_depend>message_runtime</exec_depend>
  <depend>std_msgs</depend>
</package>
