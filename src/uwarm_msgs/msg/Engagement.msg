# A plant's engagement (sim_node or driver_node: the same for both), latched on /plant/engagement.
# Published at every change and once a second. Services beside it (std_srvs/Trigger):
# /plant/arm, /plant/arm_recover, /plant/arm_take_over, /plant/disarm (a stop that holds), /plant/torque_off,
# /plant/reset_faults.
std_msgs/Header header
string state             # DISARMED | ARMED | HOLDING | FAULT
string reason            # why: the last transition's cause ("armed", "command deadline: ...", a fault)
uint32 epoch             # +1 at every arming; 0 before the first
string[] active_faults   # every active fault with its cause; arming is refused while non-empty
uint32 deadline_trips    # times the command deadline stopped the plant
float64 deadline_s       # the command deadline: no fresh command for longer means a stop (a hold)
string plant             # sim | canopen | rs232
string instance          # this plant process (host:pid:token): a controller follows one plant by it
uint8[] states_gid       # the GID of this plant's /joint_states publisher: a controller uses only its states
string clock             # steady (cycles paced by the wall clock) | lockstep (sim time: nothing runs until armed)
bool starting            # the plant is still coming up (driver.yaml startup_grace_s): a fault now may clear by itself
float64[] recover_to      # this arming's first pose, inside the position limits (uwarm arm --recover); empty: hold where armed
float64 hold_timeout_s    # a stop holds the arm this long, then torque off (0: torque off at once)
float64 hold_left_s       # HOLDING: seconds until torque off unless armed again; else 0
string writer            # the node whose /joint_command drives the arm in this arming ("" until its first command binds it)
uint32 writer_refused    # commands from other publishers, not applied (uwarm_core.writer), over the plant's life
string[] refused_writers # every other publisher refused, in the order first refused (its node, or its GID until named)
