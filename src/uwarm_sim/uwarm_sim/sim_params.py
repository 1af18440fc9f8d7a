"""sim_node's parameters, declared once (uwarm_core.params): its own, and the groups of what it runs.

Pure, so the docs' table (uwarm_tools.paramdocs) and the launcher's check of ``--arg clock``
(uwarm_tools.profile) read them without ROS; sim_node declares them on ROS (uwarm_ros.params).
"""

from __future__ import annotations

from uwarm_core.engagement import ENGAGEMENT
from uwarm_core.params import LOOP, NodeParams, Param, ParamGroup
from uwarm_ros.diagnostics import HEALTH, REALTIME

from .plant import PLANT_GROUPS
from .scenarios import SCENARIO

CLOCK_MODES = ("lockstep", "realtime")

SIM_OWN = ParamGroup("the simulator node (uwarm_sim.sim_node)", (
    Param("clock_mode", "str", "lockstep", "lockstep: one period per command, as fast as the graph; realtime: "
          "a wall timer paces it", choices=CLOCK_MODES),
    Param("lockstep.wait_for_subscribers", "strs", (), "start once each '/topic:count' has that many "
          "subscribers"),
    Param("lockstep.wait_timeout_s", "float", 30.0, "give up (exit 1) if the graph is not there by then [s]",
          lo=0.0, hi=3600.0),
    Param("lockstep.resend_s", "float", 0.5, "re-publish the state if no command came within this wall time [s]",
          lo=0.01, hi=60.0),
    Param("lockstep.command_timeout_s", "float", 10.0, "exit 1 if no command for the current step within this "
          "wall time [s]", lo=0.1, hi=3600.0),
))

SIM_NODE = NodeParams("sim_node", "the simulated arm behind the rig's topics (config/arm.yaml, config/sim.yaml, "
                      "a scenario)", (LOOP, SIM_OWN, SCENARIO, ENGAGEMENT, *PLANT_GROUPS, REALTIME, HEALTH))
