# The database holds the state of the world that is there now: published (latched) by whoever
# reset the DB's dynamic state to it, for as long as that world lasts. The simulator bridge
# publishes it on /tms_sim/world_ready once tms_db/reset_state has stored its room; the task
# scheduler serves requests once it has heard one (its ~world_topic).
Header header                # stamp: the (sim) time the world started at
string source                # the node that reset the DB (e.g. /tms_sim_bridge)
string reason                # e.g. "scenario default started"
uint32 epoch                 # the DB's reset count (TmsdbResetState's epoch)
uint32 entities              # entities whose state was replaced
uint32 records               # current rows stored
