# One task run as the journal holds it.
uint32 run_id
int32 task_id
string task_name
int32 robot_id
int32 priority
# queued, running, succeeded, aborted, preempted
string state
string message
# the request as JSON (see JournalEntry.request)
string request
# ISO 8601 UTC wall times: accepted, started running, ended ('' = not yet)
string submitted
string started
string ended
# ROS times of the same instants (0 = not yet)
float64 submitted_stamp
float64 started_stamp
float64 ended_stamp
