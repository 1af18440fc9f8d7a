"""ros2 launch uwarm_tools uwarm.launch.py profile:=sim [args:="scenario=paper_nominal clock=realtime"]

For machines with ROS 2 Jazzy installed: builds the graph of a uwarm launch profile
(config/profiles/NAME.yaml) with launch_ros, from the same profile reader that
`uwarm launch` uses, so both start the same nodes with the same params files and remaps.
With args:="engage=true" it also runs `uwarm engage`, as `uwarm launch --engage` does: once the
graph is ready, arm the plant and start the reference through their services.
As `uwarm launch`: on shutdown the plant is disarmed through /plant/disarm first (the stop helper,
uwarm_tools.stopper, run to its end before the nodes get their SIGINT; launch then signals them all
at once, with no stop order), a dead required node ends the graph, and a node with a restart policy
(the recorder) is started again, told why (resume_after), until its restarts are spent.
"""

import subprocess
import sys

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnShutdown
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from uwarm_tools.profile import RESUME_PARAMETER, load_profile

from uwarm_tools import stopper


def _node(spec, parameters):
    return Node(
        package=spec.package,
        executable=spec.executable,
        name=spec.name,
        parameters=[str(p) for p in spec.params_files] + [dict(parameters)],
        remappings=list(spec.remaps.items()),
        arguments=list(spec.args),
        output="screen",
        prefix=f"nice -n {spec.nice}" if spec.nice else None,  # as `uwarm launch` runs it
    )


def _restarting(spec, restarts=0, parameters=None):
    """The node, and the handler that starts it again when it dies (not at shutdown), told why."""
    node = _node(spec, parameters or spec.parameters)

    def again(event, context):
        if context.is_shutdown or restarts >= spec.restart.max:
            return []
        why = f"the previous {spec.name} died (exit code {event.returncode})"
        return _restarting(spec, restarts + 1, {**spec.parameters, RESUME_PARAMETER: why})

    return [node, RegisterEventHandler(OnProcessExit(target_action=node, on_exit=again))]


def _disarm_first(_context, *_args, **_kwargs):
    """The plant disarmed through its service before launch signals the nodes (blocking, bounded)."""
    cmd = [sys.executable, "-m", "uwarm_tools.stopper", "--now", "--wait", str(stopper.DISARM_WAIT_S)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=stopper.DISARM_WAIT_S * 2
                             + stopper.STARTUP_MARGIN_S).stdout
    except subprocess.TimeoutExpired:
        out = ""
    said = next((r for r in map(stopper.parse_result, out.splitlines()) if r is not None), None)
    print(f"[uwarm.launch.py] stopping: disarm of the plant: {said or 'no answer'}", flush=True)
    return []


def _nodes(context, *_args, **_kwargs):
    name = LaunchConfiguration("profile").perform(context)
    pairs = LaunchConfiguration("args").perform(context).split()
    overrides = dict(p.split("=", 1) for p in pairs)
    profile = load_profile(name, overrides)
    actions = []
    for spec in profile.nodes:
        if spec.restart is not None:
            actions += _restarting(spec)
            continue
        node = _node(spec, spec.parameters)
        actions.append(node)
        if spec.exit_ends_graph or spec.required:
            # Same rule as `uwarm launch`: a finished scenario or a dead required node ends the graph.
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=node, on_exit=[EmitEvent(event=Shutdown(reason=f"{spec.name} exited"))])))
    if str(profile.variables.get("engage", "false")).lower() == "true":
        actions.append(ExecuteProcess(
            cmd=[sys.executable, "-m", "uwarm_tools.cli", "engage", "--wait", "60",
                 "--nodes", ",".join(profile.engage_nodes)], output="screen"))
    if profile.plant is not None:
        # Registered after the nodes: launch runs the newest shutdown handlers first, so this one
        # returns (the plant disarmed, or the bound passed) before the nodes' own handlers signal them.
        actions.append(RegisterEventHandler(OnShutdown(on_shutdown=[OpaqueFunction(function=_disarm_first)])))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("profile", default_value="sim", description="config/profiles/NAME.yaml"),
        DeclareLaunchArgument("args", default_value="", description="profile arguments: 'key=value key=value'"),
        OpaqueFunction(function=_nodes),
    ])
