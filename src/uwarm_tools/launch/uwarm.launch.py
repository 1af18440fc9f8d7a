"""ros2 launch uwarm_tools uwarm.launch.py profile:=sim [args:="scenario=paper_nominal clock=realtime"]

For machines with ROS 2 Jazzy installed: builds the graph of a uwarm launch profile
(config/profiles/NAME.yaml) with launch_ros, from the same profile reader that
`uwarm launch` uses, so both start the same nodes with the same params files and remaps.
With args:="engage=true" it also runs `uwarm engage`, as `uwarm launch --engage` does: once the
graph is ready, arm the plant and start the reference through their services.
"""

import sys

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from uwarm_tools.profile import load_profile


def _nodes(context, *_args, **_kwargs):
    name = LaunchConfiguration("profile").perform(context)
    pairs = LaunchConfiguration("args").perform(context).split()
    overrides = dict(p.split("=", 1) for p in pairs)
    profile = load_profile(name, overrides)
    actions = []
    for spec in profile.nodes:
        node = Node(
            package=spec.package,
            executable=spec.executable,
            name=spec.name,
            parameters=[str(p) for p in spec.params_files] + [dict(spec.parameters)],
            remappings=list(spec.remaps.items()),
            arguments=list(spec.args),
            output="screen",
            prefix=f"nice -n {spec.nice}" if spec.nice else None,  # as `uwarm launch` runs it
        )
        actions.append(node)
        if spec.exit_ends_graph or spec.required:
            # Same rule as `uwarm launch`: a finished scenario or a dead required node ends the graph.
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=node, on_exit=[EmitEvent(event=Shutdown(reason=f"{spec.name} exited"))])))
    if str(profile.variables.get("engage", "false")).lower() == "true":
        actions.append(ExecuteProcess(
            cmd=[sys.executable, "-m", "uwarm_tools.cli", "engage", "--wait", "60",
                 "--nodes", ",".join(profile.engage_nodes)], output="screen"))
    return actions


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("profile", default_value="sim", description="config/profiles/NAME.yaml"),
        DeclareLaunchArgument("args", default_value="", description="profile arguments: 'key=value key=value'"),
        OpaqueFunction(function=_nodes),
    ])
