# State of the simulator bridge, published on /tms_sim/status.
Header header
float64 sim_time
float64 wall_time
# sim seconds per wall second over the last second
float64 real_time_factor
int64 steps
# pairs "robot|body" in contact now (robot with furniture, walls, person, other robot)
string[] contacts
# how many robot-vs-environment contacts began since start
int64 contact_events
# VICON messages published since start, per subject (parallel arrays)
string[] vicon_subjects
int64[] vicon_published
