"""Parameters declared once (issue 13 item 6): the declarations, their messages, the ROS descriptors
they give a node, and docs/parameters.md kept in step with them."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from uwarm_core.config import ConfigError, get_float, get_floats, get_int, get_str, load_params
from uwarm_core.model import ArmParams
from uwarm_core.params import NodeParams, Param, ParamGroup

ROOT = Path(__file__).resolve().parents[1]


def _message(fn: Any, *args: Any, **kwargs: Any) -> str:
    with pytest.raises(ConfigError) as err:
        fn(*args, **kwargs)
    return str(err.value)


def test_the_parameter_table_is_in_step_with_the_declarations() -> None:
    from uwarm_tools.paramdocs import COMMAND, DOC, render

    committed = (ROOT / DOC).read_text() if (ROOT / DOC).is_file() else ""
    assert committed == render(), f"{DOC} is out of step with the nodes' declarations: run `{COMMAND}`"


def test_the_declarations_load_no_ros() -> None:
    """The nodes' declarations are pure: the table (and the launcher's choices) need no rclpy."""
    code = ("import sys\nfrom uwarm_tools.paramdocs import render\nrender()\n"
            "print(sorted({m.split('.')[0] for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces')}))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


@pytest.mark.parametrize(("param", "value", "getter"), [
    (Param("physics_dt", "float", 1e-3, lo=1e-5, hi=0.01), -1.0,
     lambda p: get_float(p, "physics_dt", 1e-5, 0.01, 1e-3)),
    (Param("rho", "float", 1.0, lo=0.0, hi=10.0, lo_open=True), 0, lambda p: get_float(p, "rho", 0.0, 10.0, 1.0,
                                                                                         lo_open=True)),
    (Param("g", "floats", (1.0, 1.0), lo=0.0, lo_open=True, n=2), [1.0, "x"],
     lambda p: get_floats(p, "g", 2, 0.0, math.inf, (1.0, 1.0), lo_open=True)),
    (Param("water.strips", "int", 16, lo=1, hi=1000), 16.0, lambda p: get_int(p, "water.strips", 1, 1000, 16)),
    (Param("mode", "str", "a", choices=("a", "b")), "c", lambda p: get_str(p, "mode", ("a", "b"), "a")),
])
def test_a_declaration_words_its_errors_as_the_getters(param: Param, value: Any, getter: Any) -> None:
    given = {param.name: value}
    assert _message(param.read, given) == _message(getter, given)
    assert param.read({}) == getter({})  # and the default is the same


def test_the_messages_of_the_rules_that_were_written_per_call_site() -> None:
    assert _message(Param("seed", "int", 0, lo=0).read, {"seed": -1}) == \
        "config key 'seed' = -1 is invalid; allowed: an integer >= 0"
    assert _message(Param("sensors.counts_per_rev", "int", 16384, lo=2, hi=2**31).read,
                    {"sensors.counts_per_rev": True}) == ("config key 'sensors.counts_per_rev' = True is invalid; "
                                                          "allowed: an integer in [2, 2147483648]")
    names = Param("arm.joint_names", "strs", ("joint1", "joint2"), n=2, distinct=True)
    assert _message(names.read, {"arm.joint_names": ["a", "a"]}) == \
        "config key 'arm.joint_names' = ['a', 'a'] must be two distinct non-empty strings"
    assert _message(Param("o", "strs", (), distinct=True).read, {"o": ["a", "a"]}) == \
        "config key 'o' = ['a', 'a'] must be a list of distinct names"


def test_a_group_refuses_unknown_keys_under_its_prefixes_only() -> None:
    group = ParamGroup("g", (Param("g.a", "float", 1.0), Param("g.<name>.b", "float", None)), "gee", ("g.",))
    assert group.names == ("g.a",)  # a pattern is documented, not a key
    group.check_known({"g.a": 2.0, "other": 1})
    group.check_known({"g.x.b": 1.0}, extra=("g.x.b",))
    with pytest.raises(ConfigError, match=r"unknown gee config key\(s\) \['g\.aa'\]; known keys: \['g\.a'\]"):
        group.read({"g.aa": 1.0})
    assert group.read({}) == {"g.a": 1.0}


def test_a_bad_declaration_fails_at_import() -> None:
    with pytest.raises(ConfigError, match="out of range"):
        Param("x", "float", 5.0, lo=0.0, hi=1.0)
    with pytest.raises(ValueError, match="declared twice"):
        ParamGroup("g", (Param("x", "float", 0.0), Param("x", "float", 0.0)))
    with pytest.raises(ValueError, match="declared differently"):
        NodeParams("n", "", (ParamGroup("a", (Param("x", "float", 0.0),)),
                             ParamGroup("b", (Param("x", "float", 1.0),))))


def test_the_cores_defaults_are_their_declarations() -> None:
    from uwarm_control.adrc_config import AdrcConfig
    from uwarm_sim.actuators import ACTUATORS, Actuators
    from uwarm_sim.sensors import SENSORS, SensorConfig

    assert AdrcConfig.from_params({}) == AdrcConfig()
    assert Actuators.from_params({}) == Actuators()
    assert SensorConfig.from_params({}) == SensorConfig()
    assert Actuators().command_delay_s == ACTUATORS["actuators.command_delay_s"].default
    assert SensorConfig().counts_per_rev == SENSORS["sensors.counts_per_rev"].default
    assert ArmParams().strips == 16


def test_every_key_of_the_config_files_is_declared() -> None:
    """What the project's files set for a declared node, its declaration knows (patterns included)."""
    from uwarm_tools.paramdocs import declared_nodes

    files = {"sim_node": ["arm.yaml", "sim.yaml"], "reference_node": ["arm.yaml", "reference.yaml"],
             "adrc_node": ["arm.yaml", "adrc.yaml", "pd_fl.yaml", "csmc.yaml", "pid_fl.yaml", "pid.yaml"],
             "recorder_node": ["recorder.yaml"],
             "driver_node": ["arm.yaml", "driver.yaml"], "virtual_hw_node": ["arm.yaml", "driver.yaml"],
             "live_node": []}  # live_node: the profiles' inline parameters only
    # arm.yaml's /** section is every node's; these parts of it only the plants read, and friction.*
    # (the nominal friction) only the hosts of the controllers.
    # loop.command_delay_s, the controllers' model of the delay, likewise.
    mine = ("friction.", "loop.command_delay_s")
    not_theirs = {"reference_node": ("actuators.", "plant.", *mine), "adrc_node": ("actuators.", "plant."),
                  "sim_node": mine,
                  # driver.yaml's /** section is the driver's and the virtual hardware's: each reads its part
                  "driver_node": ("actuators.", "initial_position", "virtual_", *mine),  # composed: declared
                  "virtual_hw_node": ("plant.deadline_periods", *mine)}
    scenarios = sorted((ROOT / "config" / "scenarios").glob("*.yaml"))
    for node in declared_nodes():
        names = {p.name for p in node.params}
        patterns = tuple(p.name.split("<")[0] for p in node.params if p.pattern)
        for scenario in scenarios if node.node not in ("recorder_node", "live_node") else [None]:
            paths = [ROOT / "config" / f for f in files[node.node]] + ([scenario] if scenario else [])
            given = [k for k in load_params(paths, node.node) if not k.startswith(not_theirs.get(node.node, ()))]
            unknown = [k for k in given if k not in names and not (patterns and k.startswith(patterns))]
            assert not unknown, (node.node, scenario, unknown)


# ----------------------------------------------------------------------------- on ROS
def _node(ros: Any, name: str, **overrides: Any) -> Any:
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from uwarm_ros.rosutil import make_node_options

    peer, _executor = ros
    return Node(name, context=peer.context, **make_node_options(),
                parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_a_node_gets_its_descriptors_and_every_default(ros: Any) -> None:
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter
    from uwarm_ros.params import declare_params
    from uwarm_sim.plant import PLANT
    from uwarm_sim.sim_params import SIM_NODE

    node = _node(ros, "sim_node", **{"loop.rate_hz": 20, "initial_position": 0.5, "physics_dt": -1.0})
    try:
        p = declare_params(node, SIM_NODE)
        # Given: the declared type (an integer for a float, a scalar broadcast to the list).
        assert p["loop.rate_hz"] == 20.0 and isinstance(p["loop.rate_hz"], float)
        assert p["initial_position"] == [0.5, 0.5]
        rate = node.describe_parameter("loop.rate_hz")
        assert rate.read_only and rate.type == ParameterType.PARAMETER_DOUBLE
        assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == (1.0, 1000.0)
        assert rate.description == SIM_NODE["loop.rate_hz"].description
        # Not given: declared with the default, or (computed) without a value, but described.
        assert p["water.strips"] == 16 and node.describe_parameter("water.strips").integer_range[0].to_value == 1000
        assert node.describe_parameter("clock_mode").additional_constraints == "one of: lockstep, realtime"
        assert "disturbance.start_s" not in p and node.has_parameter("disturbance.start_s")
        assert "10 for eq19" in node.describe_parameter("disturbance.start_s").description
        assert p["lockstep.wait_for_subscribers"] == []
        assert node.get_parameter("lockstep.wait_for_subscribers").type_ == Parameter.Type.STRING_ARRAY
        # Refused by its declaration: left as given, so the core says why, in its words.
        assert p["physics_dt"] == -1.0
        with pytest.raises(ConfigError, match=r"'physics_dt' = -1\.0 is out of range; allowed range \[1e-05, 0\.01\]"):
            PLANT["physics_dt"].read(p)
        # Read-only: ROS refuses a change.
        result = node.set_parameters([Parameter("loop.rate_hz", value=50.0)])[0]
        assert not result.successful and "read-only" in result.reason
    finally:
        node.destroy_node()


def test_descriptors_reach_a_parameter_client(ros: Any) -> None:
    """What `ros2 param describe` asks: the describe_parameters service of a running node."""
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
    from uwarm_control.reference_params import REFERENCE_NODE
    from uwarm_ros.params import declare_params

    peer, executor = ros
    node = _node(ros, "reference_node")
    executor.add_node(node)
    try:
        declare_params(node, REFERENCE_NODE)

        def call(srv: Any, name: str, request: Any) -> Any:
            client = peer.create_client(srv, f"/reference_node/{name}")
            assert client.wait_for_service(timeout_sec=10.0)
            future = client.call_async(request)
            t_end = time.monotonic() + 10.0
            while not future.done() and time.monotonic() < t_end:
                executor.spin_once(timeout_sec=0.1)
            return future.result()

        names = call(ListParameters, "list_parameters", ListParameters.Request()).result.names
        assert {"source", "approach.velocity_limit", "reference.planned.goal", "arm.link_mass"} <= set(names)
        # Every parameter answers a get (a statically typed one without a value would fail them all).
        assert len(call(GetParameters, "get_parameters", GetParameters.Request(names=names)).values) == len(names)
        source, goal = call(DescribeParameters, "describe_parameters",
                            DescribeParameters.Request(names=["source", "reference.planned.goal"])).descriptors
        assert not source.read_only and source.additional_constraints == "one of: analytic, trajectory, planned"
        assert goal.read_only and goal.additional_constraints == "2 numbers"
    finally:
        executor.remove_node(node)
        node.destroy_node()
