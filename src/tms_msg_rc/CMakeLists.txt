cmake_minimum_required(VERSION 3.0.2)
project(tms_msg_rc)
find_package(catkin REQUIRED COMPONENTS message_generation std_msgs)

add_service_files(FILES rc_robot_control.srv tms_rc_katana.srv tms_rc_pmove.srv )
generate_messages(DEPENDENCIES std_msgs)
catkin_package(CATKIN_DEPENDS message_runtime std_msgs)
