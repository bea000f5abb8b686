Header header
tms_msg_sim/ObjectState[] objects
