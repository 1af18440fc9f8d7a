"""uwarm_sim: the simulator of the 2-DOF underwater arm alone (actuators, sensors, disturbances,
plant, scenarios; ROS-free) and sim_node. The arm model and its kernel are uwarm_core's."""
