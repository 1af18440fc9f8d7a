"""adrc_node's parameters, declared once (uwarm_core.params), without ROS: the control loop's own
keys, what its controllers read through ``make_controller``, and the loop process's options. A
composed driver_node hosts the same loop and takes the same keys (uwarm_driver.driver_params).
"""

from __future__ import annotations

from uwarm_core.params import NodeParams
from uwarm_ros.diagnostics import HEALTH, REALTIME

from . import registry
from .controllers import controller_groups
from .guard import GUARD
from .loop_runner import LOOP_RUNNER

LOOP_GROUPS = (LOOP_RUNNER, GUARD, *controller_groups())  # what a host of the loop declares
_FILES = ", ".join(dict.fromkeys(d.config_text for d in registry.descriptors()))
ADRC_NODE = NodeParams("adrc_node", f"the control loop and every controller, switchable at run time "
                       f"(config/arm.yaml, {_FILES})", (*LOOP_GROUPS, REALTIME, HEALTH))
