cmake_minimum_required(VERSION 3.0.2)
project(tms_db)
find_package(catkin REQUIRED COMPONENTS rospy std_msgs tms_msg_db)
catkin_python_setup()
catkin_package(CATKIN_DEPENDS rospy std_msgs tms_msg_db)
file(GLOB tms_db_SCRIPTS ${PROJECT_SOURCE_DIR}/scripts/*)
# Plain install(), not catkin_install_python(): the latter also writes devel-space wrappers whose
# shebang is PYTHON_EXECUTABLE (/usr/bin/python3), which bypasses the venv (smach lives there).
# In the devel space rosrun finds the scripts in scripts/; their shebang is `env python3`.
if(tms_db_SCRIPTS)
  install(PROGRAMS ${tms_db_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
install(DIRECTORY config DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
