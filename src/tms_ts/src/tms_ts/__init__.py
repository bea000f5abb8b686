"""Task scheduler of ROS-TMS: RPN task strings to SMACH state machines of rp_cmd ServiceStates."""
