cmake_minimum_required(VERSION 3.0.2)
project(tms_bringup C)
find_package(catkin REQUIRED COMPONENTS rospy roslaunch tms_db tms_ts tms_ur)
catkin_python_setup()
catkin_package(CATKIN_DEPENDS rospy roslaunch tms_db tms_ts tms_ur)
# preloaded by the bringup so that roscpp nodes (rosout, rosbag) bind to loopback too
add_library(tms_loopback SHARED src/loopback_bind.c)
target_link_libraries(tms_loopback ${CMAKE_DL_LIBS})
install(TARGETS tms_loopback LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION})
file(GLOB tms_bringup_SCRIPTS ${PROJECT_SOURCE_DIR}/scripts/*)
# Plain install(), not catkin_install_python(): the latter also writes devel-space wrappers whose
# shebang is PYTHON_EXECUTABLE (/usr/bin/python3), which bypasses the venv (smach lives there).
# In the devel space rosrun finds the scripts in scripts/; their shebang is `env python3`.
if(tms_bringup_SCRIPTS)
  install(PROGRAMS ${tms_bringup_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
