# One entity record of the ROS-TMS database (field list of the original).
# Units: m and rad (REP 103). Ids: 1xxx person, 2xxx robot, 3xxx sensor, 4xxx structure,
# 5xxx space, 6xxx furniture, 7xxx object, 8xxx task, 9xxx subtask.
string time
string type
int32 id
string name
float64 x
float64 y
float64 z
float64 rr
float64 rp
float64 ry
float64 offset_x
float64 offset_y
float64 offset_z
string joint
float64 weight
string rfid
string etcdata
int32 place
string extfile
int32 sensor
float64 probability
int32 state
string task
string note
string tag
