"""The `uwarm` front door: ros2-run resolution, profiles, and the launcher's supervision."""

from __future__ import annotations

import ast
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from support import PACKAGES

ROOT = Path(__file__).resolve().parents[1]
UWARM = [sys.executable, "-m", "uwarm_tools.cli"]


def _entry_points() -> list[tuple[str, str]]:
    """(package, executable) for every console script any setup.py declares."""
    out = []
    for setup in sorted(ROOT.glob("src/*/setup.py")):
        tree = ast.parse(setup.read_text())
        for node in ast.walk(tree):
            if not isinstance(node, ast.Dict):
                continue
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    out += [(setup.parent.name, spec.split(" = ")[0].strip()) for spec in ast.literal_eval(value)]
    return out


def test_every_package_is_in_the_ament_index(ros_workspace):
    for pkg in PACKAGES:
        marker = ros_workspace / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg
        assert marker.is_file(), marker


def test_every_executable_resolves_like_ros2_run(ros_workspace):
    from uwarm_tools.ament import resolve_executable

    eps = _entry_points()
    assert {("uwarm_sim", "sim_node"), ("uwarm_control", "adrc_node"), ("uwarm_control", "reference_node"),
            ("uwarm_tools", "recorder_node")} <= set(eps)
    for pkg, exe in eps:
        path = resolve_executable(pkg, exe)
        assert path == ros_workspace / pkg / "lib" / pkg / exe
        assert os.access(path, os.X_OK)


def test_a_moved_executable_is_named_with_its_new_package(ros_workspace):
    from uwarm_tools.ament import ResolveError, resolve_executable

    moved = r"moved to package 'uwarm_virtual' \(uwarm run uwarm_virtual virtual_hw_node\)"
    with pytest.raises(ResolveError, match=moved):
        resolve_executable("uwarm_driver", "virtual_hw_node")
    assert resolve_executable("uwarm_virtual", "virtual_hw_node").is_file()


def test_uwarm_run_execs_the_resolved_executable(ros_workspace):
    out = subprocess.run([*UWARM, "run", "uwarm_tools", "uwarm", "profiles"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert "sim" in out.stdout.split()


@pytest.mark.parametrize(("pkg", "exe", "param", "key"), [
    ("uwarm_sim", "sim_node", "loop.rate_hz:=-5.0", "loop.rate_hz"),
    ("uwarm_control", "adrc_node", "loop.rate_hz:=0.0", "loop.rate_hz"),
    ("uwarm_control", "reference_node", "loop.rate_hz:=5000.0", "loop.rate_hz"),
])
def test_nodes_refuse_invalid_parameters_naming_key_and_range(ros_workspace, pkg, exe, param, key):
    cfg = ROOT / "config"
    params = [cfg / "arm.yaml", cfg / "adrc.yaml"] if pkg != "uwarm_tools" else []
    cmd = [*UWARM, "run", pkg, exe, "--ros-args"]
    for p in params:
        cmd += ["--params-file", str(p)]
    out = subprocess.run([*cmd, "-p", param], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    text = out.stdout + out.stderr
    assert f"'{key}'" in text and "allowed range" in text, text


def test_every_node_reads_the_one_rate_key_and_the_old_ones_are_refused_by_name():
    from uwarm_core.config import RATE_KEY, ConfigError, control_rate_hz, load_params

    cfg = ROOT / "config"
    files = {"sim_node": ["arm", "sim"], "driver_node": ["arm", "driver"], "virtual_hw_node": ["arm", "driver"],
             "adrc_node": ["arm", "adrc"], "reference_node": ["arm", "reference"]}
    for node, names in files.items():
        p = load_params([cfg / f"{n}.yaml" for n in names], node)
        assert p[RATE_KEY] == control_rate_hz(p) == 20.0, node
    for old in ("rate_hz", "control_rate_hz"):
        with pytest.raises(ConfigError, match=rf"'{old}' was renamed 'loop\.rate_hz'"):
            control_rate_hz({old: 20.0, RATE_KEY: 20.0})


def test_the_period_of_a_rate_is_one_rounding_for_the_plant_and_the_controllers():
    """At a rate that does not divide 1e9 ns the stamps' period and a controller's dt are the same
    number (1 / 30 would put the law on another clock than the sim's k * period_ns stamps)."""
    from uwarm_control.controllers import make_controller
    from uwarm_control.loop_runner import ControlLoop
    from uwarm_core.config import RATE_KEY, load_params, period_ns, period_s

    assert (period_ns(20.0), period_s(20.0)) == (50_000_000, 0.05)
    assert period_ns(30.0) == 33_333_333 and period_s(30.0) == 0.033333333 != 1.0 / 30.0
    cfg = ROOT / "config"
    p = {**load_params([cfg / "arm.yaml", cfg / "adrc.yaml"], "adrc_node"), RATE_KEY: 30.0}
    assert make_controller("adrc", p).dt == ControlLoop(p, warm_up=False).dt == period_s(30.0)


def test_unknown_package_and_executable_are_clear_errors(ros_workspace):
    out = subprocess.run([*UWARM, "run", "no_such_pkg", "x"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "package 'no_such_pkg' not found" in out.stderr
    out = subprocess.run([*UWARM, "run", "uwarm_sim", "nope"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "no executable 'nope'" in out.stderr and "sim_node" in out.stderr


def test_unknown_profile_lists_the_available_ones(ros_workspace):
    out = subprocess.run([*UWARM, "launch", "nope"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "unknown profile 'nope'" in out.stderr and "sim" in out.stderr


def _config_copy(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "config", tmp_path / "config")
    return tmp_path


def _write_profile(root: Path, name: str, nodes: list[dict], args: dict | None = None) -> None:
    (root / "config" / "profiles" / f"{name}.yaml").write_text(
        yaml.safe_dump({"description": "test", "args": args or {}, "nodes": nodes}))


def test_profile_errors_name_the_field(tmp_path):
    from uwarm_tools.profile import ProfileError, load_profile

    root = _config_copy(tmp_path)
    _write_profile(root, "bad_file", [{"name": "a", "package": "uwarm_sim", "executable": "sim_node",
                                       "params": ["config/missing.yaml"]}])
    with pytest.raises(ProfileError, match="params file not found"):
        load_profile("bad_file", root=root)
    _write_profile(root, "bad_field", [{"name": "a", "package": "uwarm_sim", "executable": "sim_node",
                                        "colour": "red"}])
    with pytest.raises(ProfileError, match=r"unknown field\(s\) \['colour'\]"):
        load_profile("bad_field", root=root)
    _write_profile(root, "bad_var", [{"name": "a", "package": "p", "executable": "e", "args": ["${nope}"]}])
    with pytest.raises(ProfileError, match=r"unknown substitution \$\{nope\}"):
        load_profile("bad_var", root=root)
    with pytest.raises(ProfileError, match="has no argument"):
        load_profile("sim", {"colour": "red"}, root=root)


def test_profile_substitution_and_ros_args(tmp_path):
    from uwarm_tools.profile import load_profile

    root = _config_copy(tmp_path)
    prof = load_profile("sim", {"scenario": "paper_nominal", "run": "r1"}, root=root)
    sim = next(n for n in prof.nodes if n.name == "sim_node")
    assert root / "config" / "scenarios" / "paper_nominal.yaml" in sim.params_files
    rec = next(n for n in prof.nodes if n.name == "recorder_node")
    assert rec.parameters["output_dir"] == "bags/r1" and rec.parameters["use_sim_time"] is True
    args = rec.ros_args(rec.write_overrides(tmp_path / "rec.yaml"))
    assert args[:3] == ["--ros-args", "-r", "__node:=recorder_node"]
    # Inline parameters come as the last params file, so they win over the profile's files.
    assert args[-1] == str(tmp_path / "rec.yaml")
    written = yaml.safe_load((tmp_path / "rec.yaml").read_text())
    assert written["recorder_node"]["ros__parameters"]["use_sim_time"] is True
    # A wall-clock scenario profile runs the scenario's length from the trajectory's start.
    scen = root / "config" / "scenarios" / "paper_nominal.yaml"
    scen.write_text(scen.read_text().replace("duration_s: 20.0", "duration_s: 7.5"))
    for name in ("hil", "hil_composed"):
        ref = next(n for n in load_profile(name, {"scenario": "paper_nominal"}, root=root).nodes
                   if n.name == "reference_node")
        assert ref.parameters["end_after_s"] == 7.5 and ref.exit_ends_graph, name


def _idle_profile_env(tmp_path: Path) -> dict[str, str]:
    """A config copy with profile `idle` (one node that runs until stopped), as the environment."""
    root = _config_copy(tmp_path)
    _write_profile(root, "idle", [
        {"name": "reference_node", "package": "uwarm_control", "executable": "reference_node",
         "params": ["config/reference.yaml"]},
    ])
    return {**os.environ, "UWARM_ROOT": str(root)}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is dead for our purpose; ps tells.
    state = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True).stdout.strip()
    return bool(state) and not state.startswith("Z")


def _child_pids(output: str) -> list[int]:
    return [int(line.split("(pid ")[1].split(")")[0]) for line in output.splitlines() if "(pid " in line]


@pytest.mark.timeout(120)
def test_launch_reports_a_node_dying_at_start_and_leaves_no_orphans(ros_workspace, tmp_path):
    root = _config_copy(tmp_path)
    _write_profile(root, "dies", [
        {"name": "reference_node", "package": "uwarm_control", "executable": "reference_node",
         "params": ["config/reference.yaml"]},
        {"name": "broken_sim", "package": "uwarm_sim", "executable": "sim_node", "start_delay_s": 0.5,
         "params": ["config/arm.yaml"], "parameters": {"physics_dt": -1.0}},
    ])
    env = {**os.environ, "UWARM_ROOT": str(root)}
    out = subprocess.run([*UWARM, "launch", "dies"], capture_output=True, text=True, timeout=100, env=env)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "broken_sim died (exit code 2)" in out.stdout
    assert "'physics_dt'" in out.stdout  # the node's own error reaches the user
    pids = _child_pids(out.stdout)
    assert len(pids) == 2
    assert not any(_alive(p) for p in pids)


@pytest.mark.timeout(120)
def test_launch_stops_cleanly_on_sigint_and_on_duration(ros_workspace, tmp_path):
    env = _idle_profile_env(tmp_path)
    out = subprocess.run([*UWARM, "launch", "idle", "--duration", "3"], capture_output=True, text=True,
                         timeout=100, env=env)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "duration 3 s reached" in out.stdout
    proc = subprocess.Popen([*UWARM, "launch", "idle"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    time.sleep(4)
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, stdout
    assert "stopping (interrupted)" in stdout
    assert not any(_alive(p) for p in _child_pids(stdout))


@pytest.mark.timeout(120)
def test_sigkilled_launcher_leaves_no_orphans(ros_workspace, tmp_path):
    env = _idle_profile_env(tmp_path)
    proc = subprocess.Popen([*UWARM, "launch", "idle"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    line = ""
    t_end = time.monotonic() + 60
    while "(pid " not in line and time.monotonic() < t_end:
        line = proc.stdout.readline()
    pids = _child_pids(line)
    assert pids, "launcher did not start its node"
    proc.kill()
    proc.wait()
    t_end = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)


def test_rig_profile_is_the_real_rig_and_starts_disarmed():
    """`uwarm launch rig`: the driver on real drives (no virtual hardware), and no launch can arm it."""
    from uwarm_core.config import load_params
    from uwarm_tools.profile import ProfileError, load_profile

    prof = load_profile("rig")
    # the live view (live_node) arms only when a person presses its button: a person's call, as uwarm arm
    assert [n.name for n in prof.nodes] == ["recorder_node", "live_node", "reference_node", "adrc_node", "driver_node"]
    driver = next(n for n in prof.nodes if n.name == "driver_node")
    assert not [k for k in driver.parameters if "virtual" in k]
    assert "engage" not in prof.variables  # arming the rig is a person's `uwarm arm`, never the launcher's
    with pytest.raises(ProfileError, match="engage"):
        load_profile("rig", {"engage": "true"})
    p = {**load_params(list(driver.params_files), "driver_node"), **driver.parameters}
    assert p["transport"] == "canopen" and p["canopen.interface"] == "socketcan"
    assert p.get("virtual_hold_until_torque", False) is False
    adrc = next(n for n in prof.nodes if n.name == "adrc_node")
    assert adrc.parameters["reference_sync"] == "latest" and "use_sim_time" not in adrc.parameters
    assert load_profile("rig", {"transport": "rs232"}).nodes[-1].parameters["transport"] == "rs232"


def test_the_drive_side_is_set_at_launch_and_each_hil_graph_has_its_own_endpoints(monkeypatch):
    """Port, CAN interface and channel, node ids: launch arguments. Not given, the rig keeps driver.yaml's
    (an argument defaulting to null leaves its parameter out); a bad one is refused before anything starts.
    The hil profiles derive the box's pty link and the CAN bus key from the ROS domain, for both nodes."""
    from uwarm_core.paths import runtime_dir
    from uwarm_tools.profile import ProfileError, load_profile

    keys = ("rs232.port", "canopen.interface", "canopen.channel", "canopen.node_ids")

    def drive_side(name: str, args: dict[str, str]) -> dict[str, dict]:
        return {n.name: {k: n.parameters[k] for k in keys if k in n.parameters}
                for n in load_profile(name, args).nodes if n.name in ("driver_node", "virtual_hw_node")}

    for rig in ("rig", "rig_composed"):
        assert drive_side(rig, {}) == {"driver_node": {}}  # config/driver.yaml decides
        given = {"rs232_port": "/dev/ttyUSB1", "can_interface": "pcan", "can_channel": "PCAN_USBBUS1",
                 "node_ids": "[3,4]"}
        assert drive_side(rig, given)["driver_node"] == dict(zip(keys, ["/dev/ttyUSB1", "pcan", "PCAN_USBBUS1", [3, 4]],
                                                                 strict=True))
        with pytest.raises(ProfileError, match=r"--arg node_ids=\[3, 200\]: config key 'canopen.node_ids\[1\]' = "
                                               r"200 is out of range; allowed range \[1, 127\]"):
            load_profile(rig, {"node_ids": "[3,200]"})
    graphs = {}
    for d in (5, 6):
        monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
        for hil in ("hil", "hil_composed"):
            side = drive_side(hil, {})
            assert side["driver_node"] == side["virtual_hw_node"], side  # one link, one bus, one set of ids
            graphs[(d, hil)] = side["driver_node"]
        assert graphs[(d, "hil")] == graphs[(d, "hil_composed")] == {
            "rs232.port": str(runtime_dir() / f"d{d}" / "ttyRIG"), "canopen.interface": "udp_multicast",
            "canopen.channel": f"uwarm-hil:d{d}", "canopen.node_ids": [1, 2]}
    assert drive_side("hil", {"rs232_port": "/tmp/x/tty", "can_channel": "k"})["virtual_hw_node"]["rs232.port"] == \
        "/tmp/x/tty"


def test_a_profile_splits_into_one_hosts_part_by_node_names():
    from uwarm_tools.profile import ProfileError, load_profile

    prof = load_profile("hil")
    rig = prof.part(only=["driver_node", "virtual_hw_node"])
    top = prof.part(without=["driver_node", "virtual_hw_node"])
    assert [n.name for n in rig.nodes] == ["virtual_hw_node", "driver_node"]
    assert {n.name for n in top.nodes} | {n.name for n in rig.nodes} == {n.name for n in prof.nodes}
    assert prof.part() == prof
    with pytest.raises(ProfileError, match=r"no node\(s\) \['drivr_node'\]; its nodes: \["):
        prof.part(only=["drivr_node"])
    with pytest.raises(ProfileError, match="not both"):
        prof.part(only=["driver_node"], without=["adrc_node"])
    with pytest.raises(ProfileError, match="no node left"):
        prof.part(without=[n.name for n in prof.nodes])


def test_a_nodes_nice_value_is_checked_and_applied(ros_workspace, tmp_path):
    """``nice`` (the live bridge's, in the profiles) is refused outside [0, 19] by name, and the
    launcher starts the node with it: the node's own nice value, read from /proc."""
    from uwarm_tools.profile import ProfileError, load_profile

    (tmp_path / "checks").mkdir()
    root = _config_copy(tmp_path / "checks")
    for bad in (-5, 20, 2.5, "high"):
        _write_profile(root, "bad_nice", [{"name": "a", "package": "uwarm_sim", "executable": "sim_node", "nice": bad}])
        with pytest.raises(ProfileError, match=r"'nice' = .*allowed range \[0, 19\]"):
            load_profile("bad_nice", root=root)
    assert {n.name: n.nice for n in load_profile("hil", root=root).nodes}["live_node"] == 10
    env = _idle_profile_env(tmp_path)
    profiles = Path(env["UWARM_ROOT"]) / "config" / "profiles"
    doc = yaml.safe_load((profiles / "idle.yaml").read_text())
    doc["nodes"][0]["nice"] = 7
    (profiles / "idle.yaml").write_text(yaml.safe_dump(doc))
    proc = subprocess.Popen([*UWARM, "launch", "idle"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    try:
        assert proc.stdout is not None
        pid = None
        for line in proc.stdout:
            if (m := re.search(r"started \w+ \(pid (\d+)\)", line)):
                pid = int(m.group(1))
                break
        assert pid is not None
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        assert int(stat[16]) == 7, stat  # field 19 of proc(5): nice
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)


def test_restart_and_stop_order_are_read_and_checked(tmp_path):
    """``restart`` (not with ``required``), ``plant`` and ``stop_after``: the profiles' graph roles, checked by
    name; the launcher's stop order puts the plant after its commanders and the recorder last."""
    from uwarm_tools.launcher import Child, Launcher
    from uwarm_tools.profile import ProfileError, Restart, load_profile

    root = _config_copy(tmp_path)
    node = {"name": "rec", "package": "uwarm_tools", "executable": "recorder_node"}
    for bad, match in (({"restart": {"max": 0}}, r"restart\.max = 0"), ({"restart": {"tries": 2}}, "'restart' must"),
                       ({"restart": True}, "a restarted node is not required"),
                       ({"stop_after": ["nope"]}, r"stop_after names no node of the graph: \['nope'\]")):
        _write_profile(root, "bad_roles", [{**node, **bad}])
        with pytest.raises(ProfileError, match=match):
            load_profile("bad_roles", root=root)
    _write_profile(root, "two_plants", [{**node, "plant": True}, {**node, "name": "rec2", "plant": True}])
    with pytest.raises(ProfileError, match="one plant per graph"):
        load_profile("two_plants", root=root)
    prof = load_profile("hil", root=root)
    rec = next(n for n in prof.nodes if n.name == "recorder_node")
    assert rec.restart == Restart(3, 1.0) and not rec.required and rec.restart.delay_s(3) == 4.0
    assert prof.plant == "driver_node" and prof.part(without=["driver_node", "virtual_hw_node"]).plant == "driver_node"
    assert "recorder_node" in prof.engage_nodes  # an engagement waits for the recording
    launcher = Launcher(prof)
    launcher.children = [Child(spec, None, None) for spec in prof.nodes]  # type: ignore[arg-type]
    assert [c.spec.name for c in launcher._stop_order()] == [
        "adrc_node", "reference_node", "driver_node", "virtual_hw_node", "live_node", "recorder_node"]


@pytest.mark.timeout(120)
def test_a_restarted_node_whose_restarts_are_spent_stays_down_and_the_graph_goes_on(ros_workspace, tmp_path):
    """A restartable node that keeps dying: restarted max times (told why), then left down while the graph
    runs on to its --duration; the launch exits 1."""
    root = _config_copy(tmp_path)
    _write_profile(root, "flaky", [
        {"name": "recorder_node", "package": "uwarm_tools", "executable": "recorder_node", "required": False,
         "restart": {"max": 2, "backoff_s": 0.0}, "parameters": {"output_dir": str(tmp_path / "run"),
                                                                   "split_duration_s": -1.0}},  # exits 2 at start
        {"name": "reference_node", "package": "uwarm_control", "executable": "reference_node",
         "params": ["config/reference.yaml"], "start_delay_s": 0.2},
    ])
    env = {**os.environ, "UWARM_ROOT": str(root)}
    proc = subprocess.Popen([*UWARM, "launch", "flaky"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    lines = []
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "NOT RESTARTED" in line:
                break
        time.sleep(0.5)  # ten of the launcher's 0.05 s supervision rounds: a wrong one would be stopping by now
        assert proc.poll() is None, "".join(lines)  # the graph goes on without it
    finally:
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    text = "".join(lines) + rest
    assert proc.returncode == 1, text
    assert "recorder_node died (exit code 2): restarting it in 0 s (restart 1 of 2); the loop goes on" in text
    assert "(restart 2 of 2)" in text
    assert "recorder_node died (exit code 2) and was restarted 2 time(s) already: NOT RESTARTED" in text
    assert "stopping (interrupted)" in text and "recorder_node stayed down after its last restart" in text, text
