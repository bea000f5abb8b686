# The SMACH script emitted for a task run, published on /tms_ts/script (latched).
Header header
uint32 run_id
int32 task_id
int32 robot_id
string rpn
string script
string path
