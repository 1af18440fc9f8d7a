"""`uwarm launch PROFILE --set NODE.KEY=VALUE`: checked against the declarations before anything starts
(the close names for a typo, the range for a bad value), then the node's last inline parameter."""

from __future__ import annotations

import subprocess
import sys

import pytest
from uwarm_tools.launch_set import apply_settings, parse_setting
from uwarm_tools.profile import ProfileError, load_profile


def _node(profile, name):
    return next(n for n in profile.nodes if n.name == name)


def test_a_setting_becomes_the_nodes_last_parameter_typed_as_declared():
    items = ["driver_node.limits.torque=[8,3]", "adrc_node.law.omega_c=[12, 14]", "driver_node.limits.torque=[9,3]",
             "virtual_hw_node.rs232.baudrate=38400"]
    p = apply_settings(load_profile("hil"), items)
    assert _node(p, "driver_node").parameters["limits.torque"] == [9.0, 3.0]  # the later wins; floats as declared
    assert _node(p, "adrc_node").parameters["law.omega_c"] == [12.0, 14.0]
    assert _node(p, "virtual_hw_node").parameters["rs232.baudrate"] == 38400
    assert "limits.torque" not in _node(load_profile("hil"), "driver_node").parameters


def test_a_composed_driver_takes_the_loops_keys():
    p = apply_settings(load_profile("hil_composed"), ["driver_node.law.omega_c=[10, 11]"])
    assert _node(p, "driver_node").parameters["law.omega_c"] == [10.0, 11.0]
    with pytest.raises(ProfileError, match=r"driver_node has no parameter 'law\.omega_c'"):
        apply_settings(load_profile("hil"), ["driver_node.law.omega_c=[10, 11]"])  # not composed: adrc_node's key


@pytest.mark.parametrize(("item", "message"), [
    ("driver_node.limits.torq=[8,3]", r"driver_node has no parameter 'limits.torq'; close: limits.torque"),
    ("drive_node.limits.torque=[8,3]", r"has no node 'drive_node'; close: driver_node"),
    ("driver_node.limits.torque=[8,-3]", r"limits.torque\[1\]' = -3.0 is out of range; allowed range \[0.01, 1000\]"),
    ("driver_node.limits.torque=[8]", r"limits.torque"),
    ("adrc_node.controller=nope", r"'nope' is not a valid adrc_node controller; allowed: adrc, adrc_paper"),
    ("driver_node.canopen.node_ids=[1, 200]", r"canopen.node_ids\[1\]"),
    ("driver_node", r"--set expects NODE.KEY=VALUE"),
    ("limits.torque=[8,3]", r"has no node 'limits'"),
])
def test_a_bad_setting_is_refused_naming_what_is_allowed(item, message):
    with pytest.raises(ProfileError, match=message):
        apply_settings(load_profile("hil"), [item])


def test_values_read_as_yaml():
    assert parse_setting("a.b=[1, 2]") == ("a", "b", [1, 2])
    assert parse_setting("a.b.c=text") == ("a", "b.c", "text")
    assert parse_setting("a.b=true") == ("a", "b", True)


def test_the_launcher_refuses_before_anything_starts(tmp_path):
    """A typo: exit 2 with the close names, and no node started (no run directory, no log)."""
    run_dir = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "launch", "hil", "--arg", f"run_dir={run_dir}",
                          "--set", "driver_node.limits.torqe=[8,3]"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "close: limits.torque" in res.stderr, res.stdout + res.stderr
    assert not run_dir.exists()
