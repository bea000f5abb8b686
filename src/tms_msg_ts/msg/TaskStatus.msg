# State of one task run, published on /tms_ts/task_status at every change; a subscriber that
# connects late is sent the latest status of every queued and running run and of the last ended
# ones at once.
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
# How long the run has run, from its 'running' status to this one (0 while queued, and for a run
# that never started). duration is ROS time: sim time when sim_time is true (the simulator's
# clock, faster or slower than the wall clock), else the wall clock; wall_duration is always
# wall-clock seconds. A final status carries the run's duration (history and reports use it).
float64 duration
float64 wall_duration
bool sim_time
