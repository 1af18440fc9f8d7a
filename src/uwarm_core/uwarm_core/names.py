"""The graph's topic names and joint-name ordering, one home (the engagement's topic and services
are uwarm_core.engagement's).

sim_node and driver_node publish the same plant topics, so the rest of the graph cannot tell
them apart; the README's topic table lists each with its type.
"""

from __future__ import annotations

from collections.abc import Sequence

JOINT_STATES = "/joint_states"          # sensor_msgs/JointState: the plant's measured state (effort: applied torque)
JOINT_COMMAND = "/joint_command"        # uwarm_msgs/JointTorqueCommand: the controller's answer to a state
REFERENCE = "/reference"                # uwarm_msgs/JointReference: position, velocity, acceleration per joint
ADRC_STATE = "/adrc/state"              # uwarm_msgs/AdrcState: TD, ESO z1..z3, u, U, tau
GROUND_TRUTH = "/sim/ground_truth"      # uwarm_msgs/SimGroundTruth: the simulator's true state and disturbance
DRIVER_STATUS = "/driver/status"        # uwarm_msgs/ActuatorStatus: per-drive state words, faults, temperatures
CLOCK = "/clock"                        # rosgraph_msgs/Clock: sim time, the sim's (lockstep) or a replay's
DIAGNOSTICS = "/diagnostics"            # diagnostic_msgs/DiagnosticArray: every node's loop health at 1 Hz
RUN_CONFIG = "/uwarm/run_config"        # std_msgs/String: each node's parameters and version, latched
ROBOT_DESCRIPTION = "/robot_description"  # std_msgs/String: the plant's URDF (uwarm_core.urdf), latched
TF = "/tf"                              # tf2_msgs/TFMessage: the links' moving transforms (live_node, with tf2_msgs)
TF_STATIC = "/tf_static"                # tf2_msgs/TFMessage: the fixed ones, latched


def joint_order(names: Sequence[str], expected: Sequence[str]) -> list[int] | None:
    """Indices that put ``names`` into ``expected`` order, or None if a joint is missing.

    Messages name their joints; every consumer reorders to its own (a publisher may list them
    in any order)."""
    index = {n: i for i, n in enumerate(names)}
    if any(n not in index for n in expected):
        return None
    return [index[n] for n in expected]
