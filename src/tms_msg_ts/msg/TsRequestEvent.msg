# One ts_req call served by tms_ts_master, published on /tms_ts/request_event when it ends, so that
# a rosbag of the run holds every request and its outcome (services are not recordable).
Header header
# the request, as received
uint64 rostime
int32 task_id
int32 robot_id
int32 object_id
int32 user_id
int32 place_id
int32 priority
float64 run_timeout
int32[] timeout_subtask_ids
float64[] timeout_seconds
# the response
int32 result
string message
uint32 run_id
int32 chosen_robot_id
tms_msg_ts/RobotCandidate[] candidates
# wall-clock seconds the call took
float64 wall_duration
