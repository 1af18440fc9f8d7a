"""Issue 12's small fixes: launch arguments refused before anything starts, ints for float
parameters, make_controller's files, the controller example of docs/controllers.md, config roots that are missing."""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from uwarm_control.controllers import config_dir, make_controller
from uwarm_control.model_based import PdFl
from uwarm_control.registry import BUILTIN_NAMES as CONTROLLERS
from uwarm_core.config import ConfigError, load_params

from uwarm_driver import transport
from uwarm_tools import cli, profile

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


class NoLaunch:
    """Stands in for the Launcher: a refused profile must never get this far."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        raise AssertionError("the launcher was started for a refused profile")


@pytest.fixture
def no_launch(monkeypatch: pytest.MonkeyPatch) -> None:
    from uwarm_tools import launcher

    monkeypatch.setattr(launcher, "Launcher", NoLaunch)


# ----------------------------------------------------------------------------- --duration
@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf", "-inf", "soon"])
def test_duration_must_be_finite_and_positive(bad: str, no_launch: None, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["launch", "sim", f"--duration={bad}"])  # = form: argparse reads "-inf" as an option
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --duration" in err and repr(bad) in err, err


def test_a_good_duration_is_a_float() -> None:
    assert cli.build_parser().parse_args(["launch", "sim", "--duration", "2.5"]).duration == 2.5
    assert cli.build_parser().parse_args(["launch", "sim"]).duration is None


# ----------------------------------------------------------------------------- profile arguments
@pytest.mark.parametrize(("prof", "arg", "allowed"), [
    ("sim", "controller=lqr", "adrc, adrc_paper, pd_fl, csmc, pid_fl, pid"),
    ("rig", "controller=lqr", "adrc, adrc_paper, pd_fl, csmc, pid_fl, pid"),
    ("sim", "clock=bogus", "lockstep, realtime"),
    ("hil", "transport=usb", "canopen, rs232"),
    ("rig", "transport=usb", "canopen, rs232"),
])
def test_bad_profile_argument_is_refused_before_anything_starts(
        prof: str, arg: str, allowed: str, tmp_path: Path, no_launch: None,
        capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    assert cli.main(["launch", prof, "--arg", arg, "--arg", f"run_dir={run_dir}"]) == 2
    err = capsys.readouterr().err
    assert f"--arg {arg} is not a valid" in err and f"allowed: {allowed}" in err, err
    assert not tmp_path.joinpath("run").exists()  # no junk run directory, no bag


def test_every_profile_default_is_a_valid_choice() -> None:
    for name in profile.available_profiles():
        profile.load_profile(name, strict=True)  # would raise on a default outside its node's choices


def test_hard_coded_bad_choice_names_the_parameter(tmp_path: Path) -> None:
    shutil.copytree(CONFIG, tmp_path / "config")
    (tmp_path / "config" / "profiles" / "odd.yaml").write_text(yaml.safe_dump({"args": {}, "nodes": [
        {"name": "sim_node", "package": "uwarm_sim", "executable": "sim_node", "parameters": {"clock_mode": "fast"}},
    ]}))
    with pytest.raises(profile.ProfileError, match=r"parameter clock_mode = 'fast' is not a valid sim_node "
                                                   r"clock_mode; allowed: lockstep, realtime"):
        profile.load_profile("odd", root=tmp_path, strict=True)  # a profile's own literal: its test's to catch


def test_unknown_scenario_lists_the_known_ones(tmp_path: Path, no_launch: None,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from uwarm_sim.scenarios import available

    assert cli.main(["launch", "sim", "--arg", "scenario=paper_nominall", "--arg", f"run_dir={tmp_path / 'r'}"]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'paper_nominall'" in err, err
    assert f"available: {', '.join(available(CONFIG))}" in err and "paper_nominal" in err
    assert not (tmp_path / "r").exists()


def test_missing_config_root_says_which_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, no_launch: None,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("UWARM_ROOT", str(tmp_path / "nowhere"))
    missing = tmp_path / "nowhere" / "config"
    for argv in (["launch", "sim"], ["profiles"], ["demo"]):
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert f"no config directory {missing}" in err, (argv, err)
    with pytest.raises(ConfigError, match=f"no config directory {re.escape(str(missing))}"):
        config_dir()  # the controllers' root, the same rule


def test_choice_table_matches_the_nodes() -> None:
    table = profile.parameter_choices()
    # the driver's transports are its registry's: the built-ins and what packages declare (uwarm_virtual's)
    assert table[("driver_node", "transport")] == tuple(transport.available())
    assert set(transport.BUILTIN) | {"virtual_canopen"} <= set(table[("driver_node", "transport")])
    # the registry's names, as the node's declaration has them
    from uwarm_control.adrc_params import ADRC_NODE

    from uwarm_control import registry

    assert table[("adrc_node", "controller")] == registry.names() == ADRC_NODE["controller"].choices
    assert table[("driver_node", "controller")] == registry.names()
    # The declared nodes' choices are their declarations', not copies.
    from uwarm_sim.sim_params import SIM_NODE

    assert table[("sim_node", "clock_mode")] is SIM_NODE["clock_mode"].choices == ("lockstep", "realtime")


# ----------------------------------------------------------------------------- ints for floats
def test_integer_split_reaches_the_recorder_as_a_number(tmp_path: Path, ros: Any) -> None:
    """`uwarm launch sim --arg split_s=900` wrote `split_duration_s: 900` (an int): the recorder's
    DOUBLE declaration refused it at start. Every other node auto-declares and reads via get_float."""
    from rclpy.parameter import Parameter
    from uwarm_tools.recorder_node import RecorderNode

    spec = next(n for n in profile.load_profile("sim", {"split_s": "900", "run_dir": str(tmp_path / "run")}).nodes
                if n.name == "recorder_node")
    assert spec.parameters["split_duration_s"] == 900 and isinstance(spec.parameters["split_duration_s"], int)
    overrides = {k: v for k, v in spec.parameters.items() if k != "use_sim_time"}
    node, _executor = ros
    rec = RecorderNode(context=node.context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
                       + [Parameter("queue_size", value=500.0)])  # and a float for an int: the same rule
    try:
        assert rec.writer.bag.split_duration_ns == 900 * 10**9
        assert rec.writer.max_queue == 500
    finally:
        rec.close()
        rec.destroy_node()


# ----------------------------------------------------------------------------- make_controller's files
def test_make_controller_without_config_reads_the_controllers_own_file() -> None:
    for name, prefix in (("pd_fl", "pd_fl."), ("csmc", "csmc."), ("pid_fl", "pid_fl."), ("pid", "pid.")):
        own = load_params(CONFIG / f"{name}.yaml", "adrc_node")
        ctrl = make_controller(name)
        gains = {"pd_fl.kp": "kp", "pd_fl.kd": "kd", "csmc.lambda": "lam", "csmc.k": "k", "csmc.phi": "phi",
                 **{f"{c}.{g}": g for c in ("pid_fl", "pid") for g in ("kp", "ki", "kd")}}
        for key, attr in gains.items():
            if key.startswith(prefix):
                np.testing.assert_array_equal(getattr(ctrl, attr), own[key], err_msg=key)
    assert not np.array_equal(make_controller("pd_fl").kp, PdFl.DEFAULT_KP)  # the file's, not the code's
    adrc = make_controller("adrc")
    own = load_params(CONFIG / "adrc.yaml", "adrc_node")
    assert list(adrc.config.eso_omega_o) == list(np.broadcast_to(own["eso.omega_o"], 2))


def test_make_controller_reads_the_shared_rho_as_adrc_node_does(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    shutil.copytree(CONFIG, tmp_path / "config")
    adrc_yaml = tmp_path / "config" / "adrc.yaml"
    adrc_yaml.write_text(re.sub(r"(?m)^    rho: 1\.0", "    rho: 0.8", adrc_yaml.read_text()))
    monkeypatch.setenv("UWARM_ROOT", str(tmp_path))
    for name in CONTROLLERS:
        # pid has no inertia model: rho does not apply to it
        assert make_controller(name).rho == pytest.approx(0.8 if name != "pid" else 1.0), name


def test_a_file_without_the_controllers_gains_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"adrc\.yaml has no pd_fl gains \(keys pd_fl\.\*\).*config/pd_fl\.yaml"):
        make_controller("pd_fl", config=CONFIG / "adrc.yaml")
    with pytest.raises(ConfigError, match="has no csmc gains"):
        make_controller("csmc", config=CONFIG / "pd_fl.yaml")
    with pytest.raises(ConfigError, match="has no adrc gains"):
        make_controller("adrc", config=CONFIG / "csmc.yaml")
    with pytest.raises(ConfigError, match=r"pd_fl\.yaml has no pid_fl gains \(keys pid_fl\.\*\).*config/pid_fl\.yaml"):
        make_controller("pid_fl", config=CONFIG / "pd_fl.yaml")
    with pytest.raises(ConfigError, match=r"has no pid gains \(keys pid\.\*\).*config/pid\.yaml"):
        make_controller("pid", config=CONFIG / "pid_fl.yaml")
    make_controller("adrc_paper", config=CONFIG / "adrc.yaml")  # the paper's gains are the code's


def _docs_controller_example() -> str:
    text = (ROOT / "docs" / "controllers.md").read_text()
    section = text.split("## The one contract", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_docs_controller_example_runs_for_every_controller() -> None:
    code = _docs_controller_example()
    names = re.findall(r'"(adrc|adrc_paper|pd_fl|csmc|pid_fl|pid)"', code)
    assert set(names) == set(CONTROLLERS), code  # the example names every controller it claims
    q = np.array([0.5, -0.2])
    for name in CONTROLLERS:
        ns: dict[str, Any] = {"q0": q, "q": q, "dq": np.zeros(2), "qd": q + 0.1, "dqd": np.zeros(2),
                              "ddqd": np.zeros(2)}
        exec(code.replace('make_controller("adrc"', f'make_controller("{name}"'), ns)
        ctrl = ns["ctrl"]
        assert ctrl.name == name and ctrl.dt == 0.05 and np.all(np.isfinite(ns["tau"]))
        assert ctrl.rejected == 0 and set(ctrl.extras()) >= {"tau"}
        # the example's controller is the node's: the same gains as adrc_node's files give
        node_view = make_controller(name, {**load_params([CONFIG / "arm.yaml", CONFIG / "adrc.yaml",
                                                          CONFIG / "pd_fl.yaml", CONFIG / "csmc.yaml",
                                                          CONFIG / "pid_fl.yaml", CONFIG / "pid.yaml"],
                                                         "adrc_node")}, 0.05)
        node_view.reset(q)
        np.testing.assert_array_equal(node_view.update(q, np.zeros(2), q + 0.1, np.zeros(2), np.zeros(2)),
                                      ns["tau"])


# ----------------------------------------------------------------------------- ADRC and a NaN dq
def test_adrc_counts_a_nan_velocity_only_when_it_uses_measured_velocity() -> None:
    args = [np.array([0.5, -0.2]), np.array([math.nan, 0.0]), np.array([0.6, -0.1]), np.zeros(2), np.zeros(2)]
    measured = make_controller("adrc", {"nlsef.velocity": "measured"}, 0.05)
    eso = make_controller("adrc", {"nlsef.velocity": "eso"}, 0.05)
    for ctrl in (measured, eso):
        ctrl.reset(args[0])
        assert np.all(np.isfinite(ctrl.update(*args)))  # computed, not held
    assert measured.rejected == 1 and measured.last_rejection == "dq = [nan, 0.0] is not finite (z2 used)"
    assert eso.rejected == 0 and eso.last_rejection is None  # dq is not its input
    pd = make_controller("pd_fl", dt=0.05)
    pd.reset(args[0])
    np.testing.assert_array_equal(pd.update(*args), [0.0, 0.0])  # the baselines hold
    assert pd.rejected == 1


def test_a_command_whose_teardown_hangs_after_its_answer_still_exits_with_its_code() -> None:
    """uwarm_tools.cli_exit.close_bounded: once the answer is printed, a hanging teardown (here a close that never
    returns; once seen under load in `uwarm param get`) is given its grace, then the process exits with the
    command's code, the threads' stacks on stderr; a teardown that returns exits as usual."""
    import subprocess
    import sys

    prog = ("import threading, time\n"
            "from uwarm_tools.cli_exit import close_bounded\n"
            "class Op:\n"
            "    def __init__(self, hang): self.hang = hang\n"
            "    def close(self):\n"
            "        if self.hang: threading.Event().wait()\n"
            "print('[9.879, 8.491]')\n"
            "close_bounded(Op({hang}), 3, grace_s={grace})\n"
            "raise SystemExit(4)\n")
    hung = subprocess.run([sys.executable, "-c", prog.format(hang=True, grace=0.5)], capture_output=True, text=True,
                          timeout=60)
    assert hung.returncode == 3 and hung.stdout == "[9.879, 8.491]\n", (hung.returncode, hung.stdout, hung.stderr)
    assert "the teardown outlasted 0.5 s after the answer; exiting with 3" in hung.stderr
    assert "in close" in hung.stderr  # where it hung, for the next look
    clean = subprocess.run([sys.executable, "-c", prog.format(hang=False, grace=30)], capture_output=True, text=True,
                           timeout=60)
    assert clean.returncode == 4 and "outlasted" not in clean.stderr
