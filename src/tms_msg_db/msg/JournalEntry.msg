# One entry of the task-run journal (services tms_db/journal_write and tms_db/journal_read).
string KIND_RUN=run
string KIND_EVENT=event
# run: create the run's row or update it (fields given below; 0 / '' = keep); event: append one
# line to the run's log, and when state is set, also set the run's state
string kind
uint32 run_id
# ISO 8601 UTC wall time of the entry; empty = when stored
string time
# ROS time of the entry (sim time under the simulator), seconds
float64 stamp
int32 task_id
string task_name
int32 robot_id
int32 priority
# queued, running, succeeded, aborted, preempted ('' = unchanged)
string state
# event: what happened: a subtask's 'started', 'succeeded', 'aborted', 'preempted', or for the
# whole run e.g. 'accepted', 'cancel requested', 'deadline exceeded', 'scheduler restarted'
string event
# event: the subtask's state label, '' for an event of the whole run
string label
int32 subtask_id
float64[] arg
string message
# run: the request as received, as JSON (ts_req fields, deadlines, robot choice); never code
string request
