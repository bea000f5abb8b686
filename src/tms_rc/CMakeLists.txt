cmake_minimum_required(VERSION 3.0.2)
project(tms_rc)
find_package(catkin REQUIRED COMPONENTS rospy geometry_msgs nav_msgs sensor_msgs rosgraph_msgs
  tms_msg_rc tms_msg_sim)
catkin_python_setup()
catkin_package(CATKIN_DEPENDS rospy geometry_msgs nav_msgs sensor_msgs rosgraph_msgs tms_msg_rc
  tms_msg_sim)
file(GLOB tms_rc_SCRIPTS ${PROJECT_SOURCE_DIR}/scripts/*)
# Plain install(), not catkin_install_python(): the latter writes devel-space wrappers whose
# shebang is PYTHON_EXECUTABLE (/usr/bin/python3), bypassing the venv.
if(tms_rc_SCRIPTS)
  install(PROGRAMS ${tms_rc_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
