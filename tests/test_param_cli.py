"""`uwarm param` against a running adrc_node over DDS: list, get, set (typed as declared), refusals
with the node's reason and the declared range, unknown keys with the close names, a missing node."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_values_take_the_declared_type():
    from uwarm_tools.param_cli import DOUBLE, DOUBLE_ARRAY, INTEGER, STRING, fits, parse_value, typed

    assert typed(parse_value("[12, 14]"), DOUBLE_ARRAY, "[12, 14]") == [12.0, 14.0]
    assert fits([12.0, 14.0], DOUBLE_ARRAY) and not fits([12, "a"], DOUBLE_ARRAY)
    assert typed(parse_value("2000"), DOUBLE, "2000") == 2000.0 and isinstance(typed(2000, DOUBLE, ""), float)
    assert typed(parse_value("3"), STRING, "3") == "3"  # a string key takes the words typed
    assert typed(parse_value("abc"), DOUBLE, "abc") == "abc" and not fits("abc", DOUBLE)  # the node says why not
    assert fits(3, INTEGER) and not fits(True, INTEGER)


@pytest.mark.timeout(90)
def test_param_list_get_set_describe_on_a_running_node(ros_workspace, domain):
    from uwarm_tools.operate import Operator
    from uwarm_tools.param_cli import ParamCommand

    files = [a for f in ("arm", "adrc", "pd_fl", "csmc", "pid_fl", "pid")
             for a in ("--params-file", str(ROOT / "config" / f"{f}.yaml"))]
    proc = subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "run", "uwarm_control", "adrc_node",
                             "--ros-args", *files], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    op = Operator("test_param_cli")
    try:
        def cmd(wait_s: float = 10.0) -> tuple[ParamCommand, io.StringIO, io.StringIO]:
            out, err = io.StringIO(), io.StringIO()
            return ParamCommand(op, "/adrc_node", wait_s, out, err), out, err

        c, out, _ = cmd(60.0)  # the node's start-up
        assert c.list() == 0
        listed = dict(line.split(": ", 1) for line in out.getvalue().splitlines())
        assert "law.omega_c" in listed and "rho" in listed and listed["controller"] == '"adrc"'

        c, out, _ = cmd()
        assert c.set("law.omega_c", "[12, 14]") == 0  # whole numbers for a double array: sent as doubles
        assert out.getvalue().strip() == "/adrc_node law.omega_c = [12.0, 14.0]"
        c, out, _ = cmd()
        assert c.get("law.omega_c") == 0 and out.getvalue().strip() == "[12.0, 14.0]"

        c, _, err = cmd()
        assert c.set("law.omega_c", "[12.0, -1.0]") == 1  # out of range: the node's reason and the range
        assert "refused law.omega_c = [12.0, -1.0]" in err.getvalue() and "(0, 100000]" in err.getvalue()
        c, _, err = cmd()
        assert c.set("controller", "nope") == 1 and "one of" in err.getvalue() and "pd_fl" in err.getvalue()
        c, out, _ = cmd()
        assert c.get("law.omega_c") == 0 and out.getvalue().strip() == "[12.0, 14.0]"  # a refusal changes nothing

        c, out, _ = cmd()
        assert c.describe("rho") == 0
        text = out.getvalue()
        assert "type: double" in text and "allowed: (0, 10]" in text and "read-only: no" in text

        c, _, err = cmd()
        assert c.get("law.omega") == 1 and "close: law.omega_c" in err.getvalue()
        gone = ParamCommand(op, "/no_such_node", 1.0, io.StringIO(), err := io.StringIO())
        assert gone.get("rho") == 2 and "nodes seen: adrc_node" in err.getvalue()
    finally:
        op.close()
        proc.terminate()
        proc.communicate(timeout=30)


@pytest.mark.timeout(60)
def test_the_cli_is_wired(ros_workspace, domain):
    """`uwarm param ...` reaches param_cli (its own --help) and a missing node exits 2, naming the domain."""
    run = [sys.executable, "-m", "uwarm_tools.cli", "param"]
    assert "uwarm param set" in subprocess.run([*run, "--help"], capture_output=True, text=True, check=True).stdout
    res = subprocess.run([*run, "get", "/adrc_node", "rho", "--wait", "0.5"], capture_output=True, text=True)
    assert res.returncode == 2 and "ROS_DOMAIN_ID" in res.stderr
