# reference_node's phase (uwarm_control.engaged_reference), latched on /reference/state: published at
# every change (an arming, a start, a hold, the approach's end, a disarm). Its scenario_zero is the run's
# scenario clock: the sim's disturbance runs on it, and a wall-clock run ends end_after_s after it.
std_msgs/Header header                  # when the change was seen, on the node's clock (sim time or wall)
string phase                            # disengaged | holding | approach | running | stopping
string source                           # what runs, or what the next start runs: analytic | trajectory | planned
uint32 epoch                            # the plant's arming epoch the phase belongs to (0: never armed)
bool scenario_started                   # the scenario's analytic reference is started: scenario_zero holds
builtin_interfaces/Time scenario_zero   # its own t = 0 (the approach's end), on the node's clock
