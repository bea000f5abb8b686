# One robot considered for a request with robot_id 0 (robot selection).
int32 robot_id
string name
# false: its capabilities (in the DB) do not cover every subtask, or planning found no way
bool capable
# estimate from robot planning for this task from the robot's current pose; seconds here are
# ROS time (sim time under the simulator), the robot's own time to do the work
float64 path_length
float64 duration
# seconds of work queued and running on the robot before this task could start
float64 waiting
# waiting + duration: the robot with the lowest cost is chosen
float64 cost
# why it is not capable, or '' 
string message
