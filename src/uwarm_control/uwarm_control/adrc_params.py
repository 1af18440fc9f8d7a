"""adrc_node's parameters, declared once (uwarm_core.params), without ROS: the control loop's own
keys, what its controllers read through ``make_controller``, and the loop process's options. A
composed driver_node hosts the same loop and takes the same keys (uwarm_driver.driver_params).
"""

from __future__ import annotations

from uwarm_core.params import NodeParams
from uwarm_ros.diagnostics import HEALTH, REALTIME

from .controllers import CONTROLLER_GROUPS
from .guard import GUARD
from .loop_runner import LOOP_RUNNER

LOOP_GROUPS = (LOOP_RUNNER, GUARD, *CONTROLLER_GROUPS)  # what a host of the loop declares
ADRC_NODE = NodeParams("adrc_node", "the control loop and every controller, switchable at run time "
                       "(config/arm.yaml, config/adrc.yaml, config/pd_fl.yaml, config/csmc.yaml, config/pid_fl.yaml, "
                       "config/pid.yaml)",
                       (*LOOP_GROUPS, REALTIME, HEALTH))
