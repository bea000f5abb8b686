cmake_minimum_required(VERSION 3.0.2)
project(tms_msg_rp)
find_package(catkin REQUIRED COMPONENTS message_generation std_msgs)

add_message_files(FILES RpCmdEvent.msg Subtask.msg)
add_service_files(FILES rp_cmd.srv rp_estimate.srv rp_stop.srv)
generate_messages(DEPENDENCIES std_msgs)
catkin_package(CATKIN_DEPENDS message_runtime std_msgs)
