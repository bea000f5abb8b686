# One rp_cmd call served by robot planning, published on /tms_rp/cmd_event when it ends, so that
# a rosbag of the run holds every request and response (services are not recordable).
Header header
# the request, as received
int32 command
int32 robot_id
float64[] arg
# the response
int32 result
float64[] val
string message
# sim (ROS) time the call started and ended
time start
time end
# wall-clock seconds the call took
float64 wall_duration
# metres the robot's base travelled during the call (VICON, ground track)
float64 path_length
