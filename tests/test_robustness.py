"""The robustness study (uwarm_lab.robustness): the variations, the payload helper, the failure
rules on constructed runs, and a small study on a LocalCluster of 2 workers."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from uwarm_control.registry import BUILTIN_NAMES as CONTROLLERS
from uwarm_core.config import ConfigError
from uwarm_lab.offline import Run, sim_params
from uwarm_lab.overrides import model_overrides

from uwarm_lab import experiment, robustness

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
LIMIT = (28.0, 11.0)


def test_payload_by_the_parallel_axis_theorem() -> None:
    m, c, izz = robustness.payload_link(1.96, 0.16, 0.0168, 0.32, 1.0)
    assert m == pytest.approx(2.96)
    assert c == pytest.approx((1.96 * 0.16 + 0.32) / 2.96)
    # Inertia about the joint is the same whichever way it is computed.
    about_joint = 0.0168 + 1.96 * 0.16 ** 2 + 1.0 * 0.32 ** 2
    assert izz + m * c * c == pytest.approx(about_joint)
    assert robustness.payload_link(1.96, 0.16, 0.0168, 0.32, 0.0) == pytest.approx((1.96, 0.16, 0.0168))


def test_variations_are_seeded_in_range_and_in_whole_physics_steps() -> None:
    a = robustness.sample_variations(300, 7, 1e-3)
    assert a == robustness.sample_variations(300, 7, 1e-3) and a != robustness.sample_variations(300, 8, 1e-3)
    col = {k: np.array([v[k] for v in a]) for k in a[0]}
    assert col["rho"].min() >= 0.7 and col["rho"].max() <= 1.3
    assert col["friction_factor"].min() >= 0.5 and col["friction_factor"].max() <= 2.0
    assert np.allclose(col["command_delay_s"] / 1e-3, np.round(col["command_delay_s"] / 1e-3))
    assert col["command_delay_s"].max() <= robustness.DELAY_MAX_S + 1e-12 and col["command_delay_s"].min() >= 0.0
    assert robustness.DELAY_MAX_S == 0.030  # the issue 21 range: the RS232 rig will likely have 15-30 ms
    assert col["current_speed"].max() <= 0.3 and col["payload_kg"].max() <= 1.0
    with pytest.raises(Exception, match="--n 0"):
        robustness.sample_variations(0, 0, 1e-3)


def test_sim_overrides_scale_friction_place_the_payload_and_set_the_current() -> None:
    nominal = sim_params(CONFIG, "paper_disturbance")
    v = {"rho": 1.0, "friction_factor": 2.0, "command_delay_s": 0.007, "position_noise_std": 1e-4,
         "velocity_noise_std": 0.01, "current_speed": 0.2, "current_heading": math.pi / 2, "payload_kg": 0.5}
    ov = robustness.sim_overrides(v, nominal)
    assert ov["actuators.coulomb_friction"] == pytest.approx([2 * x for x in nominal["actuators.coulomb_friction"]])
    assert ov["actuators.viscous_friction"] == pytest.approx([2 * x for x in nominal["actuators.viscous_friction"]])
    assert ov["water.current_velocity"] == pytest.approx([0.0, 0.2], abs=1e-12)
    assert ov["arm.link_mass"] == pytest.approx([nominal["arm.link_mass"][0], nominal["arm.link_mass"][1] + 0.5])
    assert ov["sensors.enabled"] is True and ov["actuators.command_delay_s"] == 0.007


def _run(tau: np.ndarray, e: float = 0.01) -> Run:
    n = tau.shape[0]
    t = np.arange(n + 1) * 0.05
    qd = np.zeros((n + 1, 2))
    return Run(t=t, q=qd - e, qd=qd, tau=tau)


def test_failure_rules_on_constructed_runs() -> None:
    n = 400  # 20 s at 20 Hz
    smooth = np.stack((5 * np.sin(0.5 * np.arange(n) * 0.05), np.cos(0.8 * np.arange(n) * 0.05)), axis=1)
    assert robustness.classify(_run(smooth), LIMIT)[0] is None
    # Diverged: the arm half a turn off.
    assert robustness.classify(_run(smooth, e=3.5), LIMIT)[0] == "diverged"
    assert robustness.classify(_run(smooth, e=math.nan), LIMIT)[0] == "diverged"
    # Limit-cycled: joint 2 bangs between the limits, period 2 samples, in the last 5 s only.
    cyc = smooth.copy()
    cyc[-100:, 1] = 11.0 * np.where(np.arange(100) % 2 == 0, 1.0, -1.0)
    cause, facts = robustness.classify(_run(cyc), LIMIT)
    assert cause == "limit-cycled" and facts["torque_reversals"][1] >= 98
    # The same oscillation earlier in the run (the Eq. 19 onset, say) is not a sustained one.
    early = smooth.copy()
    early[100:200, 1] = 0.5 * cyc[-100:, 1]  # +-5.5 N m, not at the limit
    assert robustness.classify(_run(np.concatenate((smooth[:300], early[100:200]))), LIMIT)[0] == "limit-cycled"
    assert robustness.classify(_run(early), LIMIT)[0] is None
    # Small chatter (noise: 1 % of the limit) is no limit cycle.
    noisy = smooth + 0.01 * np.array(LIMIT) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)[:, None]
    assert robustness.classify(_run(noisy), LIMIT)[0] is None
    # Saturated: joint 1 at its limit 25 % of the periods (smoothly: not a cycle), 15 % is fine.
    for frac, expected in ((0.25, "saturated"), (0.15, None)):
        sat = smooth.copy()
        sat[: int(frac * n), 0] = -28.0
        assert robustness.classify(_run(sat), LIMIT)[0] == expected
        assert robustness.saturated_fraction(sat, LIMIT) == pytest.approx(frac)


def test_summary_counts_causes_and_skips_diverged_rmse() -> None:
    recs: list[dict[str, Any]] = [
        {"controller": "a", "status": "ok", "failure": None, "rmse_rad": {"joint1": 0.01, "joint2": 0.02}},
        {"controller": "a", "status": "ok", "failure": "saturated", "rmse_rad": {"joint1": 0.03, "joint2": 0.04}},
        {"controller": "a", "status": "ok", "failure": "diverged", "cause": "non-finite"},
        {"controller": "a", "status": "failed (3 tries): KilledWorker"},
    ]
    (row,) = robustness.summarize(recs, ["a"])
    assert row["runs"] == 4 and row["failure_rate"] == 0.75 and row["diverged"] == 0.5 and row["saturated"] == 0.25
    assert row["median_rmse_joint1"] == pytest.approx(0.02)


def test_a_small_study_on_a_local_cluster(dask_client: Any, tmp_path: Path) -> None:
    controllers = list(CONTROLLERS)
    records, rows = robustness.study(controllers, 3, cfg=CONFIG, client=dask_client,
                                     journal=tmp_path / "r.jsonl")
    assert len(records) == 3 * len(controllers) and [r["controller"] for r in rows] == controllers
    # Run i has the same plant variation (and plant seed) for every controller.
    for i in range(3):
        same = [r["variation"] for r in records if r["index"] == i]
        assert len(same) == len(controllers) and all(v == same[0] for v in same)
    assert all(r["status"] == "ok" and "failure" in r for r in records)
    # The same study in this process gives the same records (the backend does not matter).
    serial, _ = robustness.study(controllers, 3, cfg=CONFIG, scheduler="serial")
    assert serial == records
    assert len((tmp_path / "r.jsonl").read_text().splitlines()) == len(records)


def test_the_cli_writes_table_figure_and_records_and_resumes(dask_client: Any, tmp_path: Path) -> None:
    out = tmp_path / "rb"
    argv = ["robustness", "--n", "2", "--controllers", "pd_fl", "--scheduler", dask_client.scheduler.address,
            "--out", str(out), "--no-progress"]
    assert experiment.main(argv) == 0
    md = out.with_suffix(".md").read_text()
    assert "| pd_fl | 2 |" in md and "wall time:" in md and "rb.png" in md
    assert out.with_suffix(".png").stat().st_size > 1000
    assert out.with_suffix(".csv").read_text().startswith("controller,runs,median RMSE j1 [rad]")
    out.with_suffix(".md").write_text(md + f"\n{robustness.NOTES_MARKER}\nwhy it fails\n")
    lines = out.with_suffix(".jsonl").read_text().splitlines()
    out.with_suffix(".jsonl").write_text(lines[0] + "\n")
    assert experiment.main([*argv, "--resume"]) == 0
    again = out.with_suffix(".jsonl").read_text().splitlines()
    assert len(again) == 2 and json.loads(again[0]) == json.loads(lines[0])
    rerun = out.with_suffix(".md").read_text()  # new table, the hand-written notes kept
    assert rerun.count(robustness.NOTES_MARKER) == 1 and rerun.endswith("why it fails\n") and "| pd_fl | 2 |" in rerun
    assert experiment.main(["robustness", "--controllers", "nope", "--out", str(out)]) == 2


def test_a_known_delay_draws_the_plant_within_its_tolerance_and_leaves_the_rest_as_drawn() -> None:
    assert robustness.delay_range() == (0.0, robustness.DELAY_MAX_S)
    assert robustness.delay_range(0.045) == pytest.approx((0.040, 0.050))
    assert robustness.delay_range(0.002) == pytest.approx((0.0, 0.007))  # a delay is never negative
    unknown = robustness.sample_variations(300, 7, 1e-3)
    known = robustness.sample_variations(300, 7, 1e-3, robustness.delay_range(0.045))
    d = np.array([v["command_delay_s"] for v in known])
    assert d.min() >= 0.040 - 1e-12 and d.max() <= 0.050 + 1e-12 and np.ptp(d) > 0.008
    assert np.allclose(d / 1e-3, np.round(d / 1e-3))
    # Every other factor is the same draw: the studies compare the same arms.
    assert [{k: x for k, x in v.items() if k != "command_delay_s"} for v in known] == \
        [{k: x for k, x in v.items() if k != "command_delay_s"} for v in unknown]
    for bad in (-0.001, math.nan, 0.2):
        with pytest.raises(ConfigError, match=r"--delay-known .*allowed range \[0, 0.1\] s"):
            robustness.delay_range(bad)


def test_a_study_with_a_known_delay_tells_the_controllers_and_takes_the_overlay(tmp_path: Path) -> None:
    overlay = tmp_path / "gains.yaml"
    overlay.write_text("adrc_node:\n  ros__parameters:\n    law:\n      omega_c: [9.0, 8.0]\n")
    records, rows = robustness.study(["adrc"], 2, seed=3, scheduler="serial", delay_known=0.020,
                                     overrides=model_overrides(overlay))
    assert [r["index"] for r in records] == [0, 1] and rows[0]["runs"] == 2
    for r in records:
        assert 0.015 - 1e-12 <= r["variation"]["command_delay_s"] <= 0.025 + 1e-12
        assert r["overrides"] == {"law.omega_c": [9.0, 8.0], "loop.command_delay_s": 0.02}
    tasks = robustness.tasks_for(["adrc"], [records[0]["variation"]], "paper_disturbance", 20.0, None,
                                 {"loop.command_delay_s": 0.02, "law.omega_c": [9.0, 8.0]})
    assert tasks[0]["overrides"] == {"loop.command_delay_s": 0.02, "law.omega_c": [9.0, 8.0]}
    assert "overrides" not in robustness.tasks_for(["adrc"], [records[0]["variation"]], "paper_disturbance",
                                                   20.0, None)[0]
