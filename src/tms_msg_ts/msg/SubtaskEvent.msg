# Start or end of one subtask of a task run, published on /tms_ts/subtask_event.
string STARTED=started
string SUCCEEDED=succeeded
string ABORTED=aborted
string PREEMPTED=preempted
Header header
uint32 run_id
int32 task_id
int32 robot_id
# state label in the SMACH machine (move, grasp, give, move_2, ...)
string label
int32 subtask_id
float64[] arg
# started, succeeded, aborted or preempted
string event
string message
# wall-clock seconds since the subtask started (0 for started); its ROS-time span (sim time
# under the simulator) is the difference of the started and the ending event's header stamps
float64 duration
