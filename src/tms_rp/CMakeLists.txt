cmake_minimum_required(VERSION 3.0.2)
project(tms_rp)
find_package(catkin REQUIRED COMPONENTS rospy std_msgs tms_msg_db tms_msg_rp tms_msg_rc tms_msg_sim)
catkin_python_setup()
catkin_package(CATKIN_DEPENDS rospy std_msgs tms_msg_db tms_msg_rp tms_msg_rc tms_msg_sim)
file(GLOB tms_rp_SCRIPTS ${PROJECT_SOURCE_DIR}/scripts/*)
# Plain install(), not catkin_install_python(): the latter writes devel-space wrappers whose
# shebang is PYTHON_EXECUTABLE (/usr/bin/python3), bypassing the venv (pybullet lives there).
if(tms_rp_SCRIPTS)
  install(PROGRAMS ${tms_rp_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
