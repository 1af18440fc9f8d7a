"""uwarm experiment (single runs, sweeps), the offline loop's controller/rate options, the tuning procedure."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from uwarm_control.builtin_laws import pid_inertia
from uwarm_core.config import ConfigError, load_params
from uwarm_lab.offline import Run, run_scenario, sim_params

from uwarm_control import registry
from uwarm_lab import experiment, tuned_files, tuning

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
SHORT = ["--sim-set", "duration_s=4.0"]  # past the 3 s transient, still quick


def test_metrics_of_a_known_run() -> None:
    t = np.arange(0, 21) * 1.0  # 0..20 s
    q = np.zeros((21, 2))
    qd = np.zeros((21, 2))
    qd[:, 0] = 0.1
    qd[5, 1] = -0.3  # t = 5: inside [3, 10]
    qd[15, 1] = 0.2  # t = 15: inside [13, end]
    tau = np.zeros((20, 2))
    tau[:, 0] = [0.0, 1.0] * 10
    m = experiment.metrics(Run(t=t, q=q, qd=qd, tau=tau, rejected=2))
    assert m["rmse_rad"]["joint1"] == pytest.approx(0.1)
    assert m["rmse_rad"]["joint2"] == pytest.approx(np.sqrt((0.09 + 0.04) / 21))
    assert m["rmse_after_3s_rad"]["joint2"] == pytest.approx(np.sqrt((0.09 + 0.04) / 18))
    assert m["max_abs_error_after_3s_rad"]["joint2"] == pytest.approx(0.3)
    assert m["max_abs_error_windows_rad"]["3-10"]["joint2"] == pytest.approx(0.3)
    assert m["max_abs_error_windows_rad"]["13-end"]["joint2"] == pytest.approx(0.2)
    assert m["torque_total_variation_Nm"] == {"joint1": 19.0, "joint2": 0.0}
    assert m["rejected"] == 2 and m["samples"] == 21


def test_offline_loop_takes_controller_rate_and_rho() -> None:
    run = run_scenario(CONFIG, "paper_nominal", controller="pd_fl", rate_hz=100.0, rho=0.7,
                       sim_overrides={"duration_s": 0.5})
    np.testing.assert_allclose(np.diff(run.t), 0.01)
    assert run.t.size == 51 and run.tau.shape == (50, 2) and run.controller == "pd_fl"
    with pytest.raises(ConfigError, match="unknown scenario 'nope'"):
        run_scenario(CONFIG, "nope")
    with pytest.raises(ConfigError, match="unknown controller"):
        run_scenario(CONFIG, "paper_nominal", controller="lqr", sim_overrides={"duration_s": 0.1})


def test_single_run_writes_the_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.json"
    rc = experiment.main(["--scenario", "paper_disturbance", "--controller", "csmc", "--rate", "20", "--rho", "1.3",
                          "--seed", "3", "--json", str(out), *SHORT])
    assert rc == 0
    rec = json.loads(out.read_text())
    assert rec["status"] == "ok" and rec["controller"] == "csmc" and rec["rho"] == 1.3 and rec["seed"] == 3
    for key in ("rmse_rad", "rmse_after_3s_rad", "max_abs_error_after_3s_rad", "torque_total_variation_Nm"):
        assert set(rec[key]) == {"joint1", "joint2"}
    assert "csmc on paper_disturbance" in capsys.readouterr().out


def test_unknown_names_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert experiment.main(["--scenario", "paper_nominal", "--controller", "lqr"]) == 2
    assert "unknown controller 'lqr'" in capsys.readouterr().err
    assert experiment.main(["sweep", "--controllers", "adrc,lqr", "--out", "/tmp/x"]) == 2
    assert "unknown controllers ['lqr']" in capsys.readouterr().err


def test_unknown_set_key_is_refused_with_close_matches(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.json"
    for key, close in (("rhoo", "'rho'"), ("pd_fl.kpp", "'pd_fl.kp'"), ("eso.omega", "'eso.omega_o'")):
        assert experiment.main(["--scenario", "paper_nominal", "--set", f"{key}=0.7", "--json", str(out), *SHORT]) == 2
        err = capsys.readouterr().err
        assert f"--set {key!r}: unknown controller key; did you mean {close}" in err, err
        assert not out.exists()  # refused before running
    assert experiment.main(["sweep", "--controllers", "pd_fl", "--scenarios", "paper_nominal", "--set", "kp=1",
                            "--out", str(tmp_path / "sw"), "--no-progress"]) == 2
    assert "--set 'kp': unknown controller key" in capsys.readouterr().err
    assert not (tmp_path / "sw.csv").exists()
    # Known keys still go through: a controller's gain, a shared key, an arm key from arm.yaml.
    rc = experiment.main(["--scenario", "paper_nominal", "--controller", "pd_fl", "--set", "pd_fl.kp=[120, 200]",
                          "--set", "bumpless.tau_s=0.3", "--set", "arm.torque_limit=[28, 11]", "--json", str(out),
                          *SHORT])
    assert rc == 0 and json.loads(out.read_text())["overrides"]["pd_fl.kp"] == [120, 200]


def test_json_gives_the_rho_the_controller_used(tmp_path: Path) -> None:
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)
    adrc_yaml = cfg / "adrc.yaml"
    text = adrc_yaml.read_text()
    assert "    rho: 1.0" in text
    adrc_yaml.write_text(text.replace("    rho: 1.0", "    rho: 0.9", 1))
    for controller in ("adrc", "pd_fl", "csmc"):
        out = tmp_path / f"{controller}.json"
        assert experiment.main(["--scenario", "paper_nominal", "--controller", controller, "--config-dir", str(cfg),
                                "--json", str(out), *SHORT]) == 0
        assert json.loads(out.read_text())["rho"] == 0.9, controller  # the file's, not null
    out = tmp_path / "given.json"
    assert experiment.main(["--scenario", "paper_nominal", "--rho", "1.3", "--json", str(out), *SHORT]) == 0
    assert json.loads(out.read_text())["rho"] == 1.3


def test_missing_config_dir_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "no_config"
    assert experiment.main(["--scenario", "paper_nominal", "--config-dir", str(missing)]) == 2
    assert f"config directory {missing} does not exist" in capsys.readouterr().err
    assert experiment.main(["sweep", "--config-dir", str(missing), "--out", str(tmp_path / "x")]) == 2
    assert f"config directory {missing} does not exist" in capsys.readouterr().err


def test_refused_gains_are_a_record_not_a_crash() -> None:
    rec = experiment.run_one("paper_nominal", "pd_fl", 20.0, overrides={"pd_fl.kd": 100.0},
                             sim_overrides={"duration_s": 0.2})
    assert rec["status"].startswith("refused: config keys 'pd_fl.kp', 'pd_fl.kd'")


def test_sweep_runs_the_grid_in_parallel_and_writes_csv_and_md(tmp_path: Path) -> None:
    rc = experiment.main(["sweep", "--controllers", "adrc,pd_fl", "--scenarios", "paper_nominal", "--rho", "0.7,1",
                          "--rates", "20,100", "--seeds", "0", "--jobs", "2", "--out", str(tmp_path / "t"),
                          "--json", str(tmp_path / "t.json"), "--no-progress", *SHORT])
    assert rc == 0
    rows = (tmp_path / "t.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2 and rows[0].startswith("controller,scenario,rate_hz,rho,seed,rmse j1")
    md = (tmp_path / "t.md").read_text()
    assert md.startswith("| controller | scenario |") and md.count("\n") == 2 + 8
    recs = json.loads((tmp_path / "t.json").read_text())
    # Grid order, whatever finished first; each equals the same run made alone.
    assert [(r["controller"], r["rate_hz"], r["rho"]) for r in recs][:4] == [
        ("adrc", 20.0, 0.7), ("adrc", 20.0, 1.0), ("adrc", 100.0, 0.7), ("adrc", 100.0, 1.0)]
    short = experiment.run_one("paper_nominal", "pd_fl", 20.0, sim_overrides={"duration_s": 1.0})
    assert short["status"] == "ok" and short["rmse_after_3s_rad"] == {"joint1": None, "joint2": None}
    alone = experiment.run_one("paper_nominal", "pd_fl", 100.0, 1.0, 0, sim_overrides={"duration_s": 4.0})
    assert recs[-1]["rmse_rad"] == alone["rmse_rad"]


# ----------------------------------------------------------------------------- tuning
def test_search_variables_map_to_gains() -> None:
    g = tuning.gains_from_x("pd_fl", np.log10([10.0, 20.0, 0.5, 1.0]))
    assert g == {"pd_fl.kp": pytest.approx([100.0, 400.0]), "pd_fl.kd": pytest.approx([10.0, 40.0])}
    g = tuning.gains_from_x("csmc", np.log10([2.0, 3.0, 10.0, 20.0, 0.5, 0.1]))
    assert g["csmc.k"] == pytest.approx([5.0, 2.0]) and g["csmc.lambda"] == pytest.approx([2.0, 3.0])
    g = tuning.gains_from_x("pid_fl", np.log10([10.0, 20.0, 1.0, 0.5, 2.0, 4.0]))
    # (s + wi)(s^2 + 2 zeta w s + w^2): kd = 2 zeta w + wi, kp = w^2 + 2 zeta w wi, ki = w^2 wi
    assert g == {"pid_fl.kp": pytest.approx([140.0, 480.0]), "pid_fl.ki": pytest.approx([200.0, 1600.0]),
                 "pid_fl.kd": pytest.approx([22.0, 24.0])}
    g = tuning.gains_from_x("pid", np.log10([10.0, 20.0, 1.0, 0.5, 2.0, 4.0]))
    m = pid_inertia()
    assert g["pid.kp"] == pytest.approx([140.0 * m[0], 480.0 * m[1]]) and g["pid.kd"][1] == pytest.approx(24.0 * m[1])
    assert registry.tuned() == ("adrc", "pd_fl", "csmc", "pid_fl", "pid")  # adrc_paper is the paper's
    with pytest.raises(ConfigError, match="'adrc_paper' is not tuned"):
        tuning.gains_from_x("adrc_paper", [])


def test_set_values_changes_only_the_values(tmp_path: Path) -> None:
    path = tmp_path / "csmc.yaml"
    shutil.copy(CONFIG / "csmc.yaml", path)
    before = path.read_text().splitlines()
    tuned_files.set_values(path, "adrc_node", {"csmc.k": [3.5, 2.25], "csmc.phi": [0.1, 0.2]})
    after = path.read_text().splitlines()
    assert len(before) == len(after)
    changed = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(changed) == 2 and all(a.split("#")[1:] == b.split("#")[1:] for a, b in changed)  # comments kept
    p = load_params(path, "adrc_node")
    assert p["csmc.k"] == [3.5, 2.25] and p["csmc.phi"] == [0.1, 0.2]
    with pytest.raises(ConfigError, match=r"keys \['csmc\.gamma'\] not found"):
        tuned_files.set_values(path, "adrc_node", {"csmc.gamma": 1.0})


def test_committed_gains_are_the_tuning_records() -> None:
    for name in registry.tuned():
        rec = json.loads((CONFIG / "tuned" / f"{name}.json").read_text())
        params = load_params(registry.descriptor(name).config_path(CONFIG), "adrc_node")
        for key, value in rec["gains"].items():
            assert params[key] == value, (name, key)
        assert rec["optimizer"]["seed"] == tuning.SEED
        assert [(c["scenario"], c["rho"]) for c in rec["cases"]] == list(tuning.CASES)
        # written by the current procedure: its budget, training set, held-out seeds and margins
        assert rec["evaluations"] == tuning.POPULATION * (tuning.GENERATIONS + 1)
        assert rec["training"]["seed"] == tuning.TRAIN_SEED and rec["training"]["n"] == tuning.N_TRAIN
        assert len(rec["training"]["costs"]) == tuning.N_TRAIN
        assert tuning.TRAIN_SEED not in tuning.VALIDATION_SEEDS
        assert rec["margins"]["stable"] and rec["margins"]["delay_range_ms"][1] >= 30.0


# Computed by the code before the per-core speed work (e9c1942, issue 14 item 7): the closed loop
# must give the same numbers after it. Gains pinned, so a retune of config/ does not move them;
# a change of the plant's files (config/arm.yaml, sim.yaml, the scenarios) would, and then these
# are recomputed on purpose, with the reason in the commit.
PINNED_PD = {"pd_fl.kp": [120.0, 150.0], "pd_fl.kd": [18.0, 20.0]}
PINNED_CSMC = {"csmc.lambda": [9.127, 11.73], "csmc.k": [93.05, 111.5], "csmc.phi": [8.406, 8.902]}


@pytest.mark.parametrize(("scenario", "controller", "gains", "rmse", "sum_abs_tau"), [
    ("paper_disturbance", "pd_fl", PINNED_PD, (0.11572697959111901, 0.22563141738000078), 4648.659342758372),
    ("paper_disturbance_noise", "csmc", PINNED_CSMC, (0.1324272039436022, 0.22577674277118628), 4609.844501736863),
])
def test_closed_loop_numbers_are_those_of_before_the_speed_work(scenario: str, controller: str, gains: dict,
                                                                rmse: tuple[float, float],
                                                                sum_abs_tau: float) -> None:
    run = run_scenario(CONFIG, scenario, gains, controller=controller, rate_hz=20.0, seed=3,
                       sim_overrides={"sensors.enabled": True})
    np.testing.assert_allclose(run.rmse(), rmse, rtol=1e-12)
    assert float(np.abs(run.tau).sum()) == pytest.approx(sum_abs_tau, rel=1e-12)


def test_a_known_delay_is_tuned_for_and_written_as_an_overlay(tmp_path: Path) -> None:
    obj = tuning.Objective("adrc", str(CONFIG), delay_known=0.045, fixed={"eso.order": 4})
    assert obj.fixed_keys() == {"eso.kind": "linear", "law.kind": "linear", "eso.order": 4,
                                "loop.command_delay_s": 0.045}
    assert obj.sim_overrides()["actuators.command_delay_s"] == 0.045  # the cases' plant has the delay
    assert tuning.delay_grid(0.045) == pytest.approx((0.040, 0.0425, 0.045, 0.0475, 0.050))
    assert tuning.delay_grid(None) == tuning.DELAY_GRID_S
    nominal = {"physics_dt": 1e-3}
    assert all(0.040 - 1e-12 <= v["command_delay_s"] <= 0.050 + 1e-12 for v in obj.variations(nominal))
    # The procedure itself, on a tiny budget: the record says what it was tuned for.
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)
    identified = tmp_path / "identified.yaml"  # as `uwarm identify` writes one: every node's, its own delay
    identified.write_text("/**:\n  ros__parameters:\n    loop:\n      command_delay_s: 0.011\n    friction:\n"
                          "      coulomb: [0.9, 0.5]\n      viscous: [0.3, 0.2]\n      velocity_scale: [0.02, 0.02]\n")
    rec = tuning.tune("adrc", cfg, population=5, generations=1, scheduler="serial", n_train=1, delay_known=0.005,
                      model=identified)
    assert rec["delay_known_s"] == 0.005 and rec["fixed"]["loop.command_delay_s"] == 0.005  # the known one wins
    assert rec["fixed"]["friction.coulomb"] == [0.9, 0.5] and rec["model"]["file"] == str(identified)
    assert "delay 0-10 ms" in rec["training"]["distribution"] and "0-10 ms" in rec["admissible"]
    assert all("--delay-known 0.005" in h for h in rec["held_out"])
    before = (cfg / "adrc.yaml").read_text()
    out = tuned_files.write_commissioned(rec, cfg, "python -m uwarm_lab.tuning --delay-known 0.005 --write")
    assert out == cfg / "commissioned" / "adrc_5ms.yaml" and out.with_suffix(".json").is_file()
    assert (cfg / "adrc.yaml").read_text() == before  # the default gains stay the unknown delay's
    p = load_params(out, "adrc_node")
    assert p["loop.command_delay_s"] == 0.005 and p["eso.omega_o"] == rec["gains"]["eso.omega_o"]
    assert p["friction.viscous"] == [0.3, 0.2]
    # The delay and the model are every node's, as identify's overlay they stand in for; the gains adrc_node's.
    assert load_params(out, "driver_node") == {"loop.command_delay_s": 0.005, "friction.coulomb": [0.9, 0.5],
                                               "friction.viscous": [0.3, 0.2], "friction.velocity_scale": [0.02, 0.02]}
    assert "--delay-known 0.005" in out.read_text()


def test_the_simulated_arms_commissioned_overlay_is_for_its_delay() -> None:
    """config/commissioned/: ADRC for the simulated arm's own delay is what `make demo` runs beside the default."""
    delay = float(sim_params(CONFIG, "paper_disturbance")["actuators.command_delay_s"])
    path = tuned_files.simulated_arm_overlay(CONFIG, "adrc", "paper_disturbance")
    assert json.loads(path.with_suffix(".json").read_text())["delay_known_s"] == delay


@pytest.mark.parametrize("record", sorted((CONFIG / "commissioned").glob("adrc_*ms.json")), ids=lambda p: p.stem)
def test_every_committed_commissioned_overlay_holds_its_delay_and_is_its_record(record: Path) -> None:
    """Each overlay of config/commissioned/ (the simulated arm at its own 5 ms; its RS232 rig at 9600 bps, 38 ms
    from sample to torque; about one and two periods, 46 and 96 ms) is what its record says, and its linearized loop
    holds that delay +- 5 ms at every rho."""
    rec = json.loads(record.read_text())
    p = load_params(record.with_suffix(".yaml"), "adrc_node")
    delay = rec["delay_known_s"]
    assert delay == p["loop.command_delay_s"]
    for key, value in {**rec["fixed"], **rec["gains"]}.items():
        assert p[key] == value, key
    assert rec["evaluations"] == tuning.POPULATION * (tuning.GENERATIONS + 1)
    assert rec["training"]["seed"] == tuning.TRAIN_SEED and len(rec["training"]["costs"]) == tuning.N_TRAIN
    obj = tuning.Objective("adrc", str(CONFIG), delay_known=delay)
    assert obj.admissible({k: v for k, v in p.items() if k in {**rec["fixed"], **rec["gains"]}}, tuning.RHO_SET)
    # adrc_node takes it, guard on: its fallback holds the delay plus a period (the overlay's own, if it needs one).
    from uwarm_control.controllers import controller_params
    from uwarm_control.loop_runner import ControlLoop

    ControlLoop({**controller_params(CONFIG), **p, "reference_sync": "exact"}, warm_up=False)


def test_a_commissioned_delay_the_default_fallback_cannot_hold_gets_its_own_in_the_overlay(tmp_path: Path) -> None:
    """At 80 ms the default fallback (0-110 ms) cannot hold the delay plus a period (130 ms): the overlay
    carries the default scaled down until it does, and adrc_node accepts it (without: refused, the keys named)."""
    from uwarm_control.controllers import controller_params
    from uwarm_control.loop_runner import ControlLoop

    rec = {**json.loads((CONFIG / "commissioned" / "adrc_46ms.json").read_text()), "delay_known_s": 0.08}
    rec["fixed"] = {**rec["fixed"], "loop.command_delay_s": 0.08}
    fallback = tuned_files.commissioned_fallback(rec, CONFIG)
    assert set(fallback) == {"guard.fallback.eso.omega_o", "guard.fallback.law.omega_c"}
    assert fallback["guard.fallback.law.omega_c"][0] < 4.0
    path = tmp_path / "adrc_80ms.yaml"
    path.write_text(tuned_files.overlay_text(rec, "test", fallback))
    p = {**controller_params(CONFIG), **load_params(path, "adrc_node"), "reference_sync": "exact"}
    assert p["guard.fallback.law.omega_c"] == fallback["guard.fallback.law.omega_c"]
    ControlLoop(p, warm_up=False)
    bare = {k: v for k, v in p.items() if not k.startswith("guard.fallback.")}
    with pytest.raises(ConfigError, match=r"guard.fallback.eso.omega_o.*0-130 ms"):
        ControlLoop(bare, warm_up=False)
    assert tuned_files.commissioned_fallback(json.loads((CONFIG / "commissioned" / "adrc_46ms.json").read_text()),
                                             CONFIG) == {}  # 96 ms: the default holds it
