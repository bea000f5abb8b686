cmake_minimum_required(VERSION 3.0.2)
project(tms_sim)
find_package(catkin REQUIRED COMPONENTS rospy std_msgs geometry_msgs sensor_msgs nav_msgs
  rosgraph_msgs tf2_msgs tms_msg_sim tms_msg_ts)
catkin_python_setup()
catkin_package(CATKIN_DEPENDS rospy std_msgs geometry_msgs sensor_msgs nav_msgs rosgraph_msgs
  tf2_msgs tms_msg_sim tms_msg_ts)
file(GLOB tms_sim_SCRIPTS ${PROJECT_SOURCE_DIR}/scripts/*)
# Plain install(), not catkin_install_python(): the latter also writes devel-space wrappers whose
# shebang is PYTHON_EXECUTABLE (/usr/bin/python3), which bypasses the venv (pybullet lives there).
# In the devel space rosrun finds the scripts in scripts/; their shebang is `env python3`.
if(tms_sim_SCRIPTS)
  install(PROGRAMS ${tms_sim_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
