"""Robot planning (RP) of ROS-TMS: the individual layer that turns rp_cmd subtasks into motions."""
