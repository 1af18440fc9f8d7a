"""adrc_node's parameters, as far as they are declared (uwarm_core.params), without ROS: what its
controllers read through ``make_controller``, and the loop process's options. adrc_node's own keys
are not declared yet (the note says which), nor does adrc_node declare these on ROS yet.
"""

from __future__ import annotations

from uwarm_core.params import NodeParams
from uwarm_ros.diagnostics import HEALTH, REALTIME

from .controllers import CONTROLLER_GROUPS

ADRC_NODE = NodeParams("adrc_node", "every controller, switchable at run time (config/arm.yaml, config/adrc.yaml, "
                       "config/pd_fl.yaml, config/csmc.yaml)", (*CONTROLLER_GROUPS, REALTIME, HEALTH),
                       note="The controllers' keys only, as make_controller reads them: adrc_node does not declare "
                            "its parameters yet, and its own keys (controller, reference_sync, stale_periods) are "
                            "not in this table.")
