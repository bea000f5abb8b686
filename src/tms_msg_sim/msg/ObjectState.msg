# One object as the simulated intelligent cabinet (sensor 3002) sees it.
int32 id
string name
# world frame
geometry_msgs/Pose pose
# id of the furniture it stands on (0: none)
int32 furniture_id
# position relative to that furniture's frame
geometry_msgs/Point on_furniture
# held by a robot or person: its body name, else empty
string held_by
