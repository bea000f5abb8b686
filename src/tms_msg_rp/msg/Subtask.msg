# One subtask as robot planning receives it: the rp_cmd fields without the robot.
int32 command
float64[] arg
