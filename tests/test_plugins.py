"""A controller from a package that is not uwarm's (tests/plugin_pkg), installed for one process by
its entry point, is found wherever a built-in controller is: make_controller, adrc_node's
declared choices and switchable set, the launcher's choices and profiles, the tuner, the
robustness study, ``uwarm experiment``, ``uwarm margins``, ``uwarm controllers`` and the parameter
docs. Nothing of the project is edited: the package is on the path of a fresh interpreter only, so
this process (and docs/parameters.md) never sees it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = Path(__file__).resolve().parent / "plugin_pkg"

CHECKS = r"""
import contextlib, io, json, logging, sys
from pathlib import Path

import numpy as np
from uwarm_control import registry
from uwarm_control.adrc_params import ADRC_NODE
from uwarm_control.controllers import controller_params, make_controller
from uwarm_control.loop_runner import ControlLoop
from uwarm_core.config import ConfigError
from uwarm_lab import experiment, robustness, tuning
from uwarm_tools import cli, paramdocs, profile

import uwarm_pd_gravity

logging.getLogger("uwarm_sim.plant").setLevel(logging.ERROR)
cfg, out, law = Path(sys.argv[1]), Path(sys.argv[2]), uwarm_pd_gravity.CONTROLLER
got = {}

# the registry, after the built-ins; make_controller reads the plug-in's own file
assert registry.names()[:len(registry.BUILTIN_NAMES)] == registry.BUILTIN_NAMES
assert registry.names()[-1] == "pd_gravity" and registry.descriptor("pd_gravity") is law
ctrl = make_controller("pd_gravity")
assert ctrl.name == "pd_gravity" and ctrl.kp.tolist() == [60.0, 10.0], ctrl.kp
try:
    make_controller("pd_gravity", config=cfg / "pd_fl.yaml")
    raise AssertionError("a file without its gains was taken")
except ConfigError as exc:
    assert "has no pd_gravity gains" in str(exc) and str(law.config_file) in str(exc), exc

# adrc_node: its declaration (choices, keys, files) and the loop's switchable set
assert "pd_gravity" in ADRC_NODE["controller"].choices and ADRC_NODE["pd_gravity.kp"].n == 2
assert str(law.config_file) in ADRC_NODE.summary
loop = ControlLoop({**controller_params(cfg), "reference_sync": "exact"}, warm_up=False, on_event=lambda *a: None)
assert "pd_gravity" in loop.available
assert loop.propose({"controller": "pd_gravity", "pd_gravity.kp": [70.0, 12.0]}) == (True, "")
assert loop.propose({"pd_gravity.kd": [1e5, 1e5]})[0] is False  # its own check, through the loop's

# the launcher: its choice table and the profiles' files, the composed driver's sections too
assert "pd_gravity" in profile.parameter_choices()[("adrc_node", "controller")]
sim = profile.load_profile("sim", {"controller": "pd_gravity"}, strict=True)
node = next(n for n in sim.nodes if n.name == "adrc_node")
assert law.config_file in node.params_files and node.parameters["controller"] == "pd_gravity"
rig = profile.load_profile("rig_composed", {"controller": "pd_gravity"})
assert next(n for n in rig.nodes if n.name == "driver_node").parameters["pd_gravity.kp"] == [60.0, 10.0]

# the tuner: its list, its space, one evaluation of the procedure's cost
assert "pd_gravity" in registry.tuned()
ov = tuning.Objective("pd_gravity", str(cfg), n_train=1).overrides(np.log10([60.0, 10.0, 8.0, 1.5]))
assert set(ov) == {"pd_gravity.kp", "pd_gravity.kd"} and np.allclose(ov["pd_gravity.kd"], [8.0, 1.5]), ov
got["cost"] = tuning.Objective("pd_gravity", str(cfg), n_train=1).cost_of(ov)

# the robustness study (every registered controller by default), uwarm experiment, uwarm margins
with contextlib.redirect_stdout(io.StringIO()):
    assert robustness.main(["--n", "1", "--scheduler", "serial", "--no-progress", "--out",
                            str(out.with_name("robustness"))]) == 0
    assert experiment.main(["--scenario", "paper_nominal", "--controller", "pd_gravity", "--sim-set",
                            "duration_s=4", "--set", "pd_gravity.kd=[9.0, 1.8]", "--json", str(out)]) == 0
    assert experiment.main(["sweep", "--controllers", "pd_gravity", "--sim-set", "duration_s=1", "--scheduler",
                            "serial", "--no-progress", "--out", str(out.with_name("sweep"))]) == 0
    from uwarm_control import margins
    assert margins.main(["--controller", "pd_gravity"]) == 0
listing = io.StringIO()
with contextlib.redirect_stdout(listing):
    assert cli.main(["controllers"]) == 0
got["listing"] = listing.getvalue()
got["experiment"] = json.loads(out.read_text())
got["robustness"] = [json.loads(line)["record"] for line in out.with_name("robustness.jsonl").read_text().splitlines()]

# docs/parameters.md, as it would be generated here
got["docs"] = paramdocs.render()
print(json.dumps(got))
"""


def _installed(site: Path) -> None:
    """The package's metadata as pip would write it: its entry points, found by importlib.metadata."""
    info = site / "uwarm_pd_gravity-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: uwarm-pd-gravity\nVersion: 0.1.0\n")
    (info / "entry_points.txt").write_text((PLUGIN / "entry_points.txt").read_text())


def test_a_controller_of_another_package_is_found_everywhere_a_builtin_is(tmp_path: Path) -> None:
    site = tmp_path / "site"
    _installed(site)
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(site), str(PLUGIN), *(p for p in sys.path if p)])}
    run = subprocess.run([sys.executable, "-c", CHECKS, str(ROOT / "config"), str(tmp_path / "run.json")],
                         capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert 0.0 < got["cost"] < 2.0, got["cost"]  # admissible, and the plant did not blow up
    rec = got["experiment"]
    assert rec["status"] == "ok" and rec["controller"] == "pd_gravity" and rec["overrides"]["pd_gravity.kd"] == [9, 1.8]
    assert all(0.0 < v < 1.0 for v in rec["rmse_rad"].values()), rec["rmse_rad"]
    assert "pd_gravity" in got["listing"] and "a plug-in" in got["listing"]
    studied = {r["controller"]: r["status"] for r in got["robustness"]}
    assert len(studied) == 7 and studied["pd_gravity"] == "ok", studied
    assert "| `pd_gravity.kp` |" in got["docs"] and "### PD + gravity" in got["docs"]
