# State of one task run, published on /tms_ts/task_status at every change.
string QUEUED=queued
string RUNNING=running
string SUCCEEDED=succeeded
string ABORTED=aborted
string PREEMPTED=preempted
Header header
uint32 run_id
int32 task_id
string task_name
int32 robot_id
int32 priority
# queued, running, succeeded, aborted or preempted
string state
# labels of the subtask states running now
string[] active
int32 done
int32 total
string message
# robot selection: the robots considered (empty when the request named the robot)
tms_msg_ts/RobotCandidate[] candidates
