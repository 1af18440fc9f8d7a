"""offline.run_batch: runs stepped together are each the run alone, to the bit; a failing run fails alone."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import ROOT
from uwarm_core.config import ConfigError
from uwarm_lab.offline import RunSpec, run_batch, run_scenario

from uwarm_lab import experiment, offline, robustness

CONFIG = ROOT / "config"
SHORT = {"duration_s": 4.0}  # Eq. 17's first seconds: the approach, the limits, the delay all act


def _spec(controller: str, seed: int, scenario: str = "paper_disturbance", **sim: object) -> RunSpec:
    return RunSpec(CONFIG, scenario, controller=controller, seed=seed,
                   sim_overrides={**SHORT, "sensors.enabled": True, "sensors.position_noise_std": 2e-4, **sim})


def test_runs_stepped_together_are_each_the_run_alone_to_the_bit() -> None:
    specs = [
        _spec("adrc", 0, **{"actuators.command_delay_s": 0.02}),
        _spec("pid", 1),
        _spec("pd_fl", 2, **{"actuators.command_delay_s": 0.05}),
        _spec("adrc_paper", 3, **{"actuators.coulomb_friction": [3.0, 1.5]}),
        RunSpec(CONFIG, "paper_disturbance", {"pd_fl.kd": 100.0}, controller="pd_fl", sim_overrides=SHORT),  # refused
        _spec("csmc", 4, scenario="paper_nominal"),  # another scenario: a batch of its own
        _spec("adrc", 5, **{"actuators.command_delay_s": 0.063}),
    ]
    together = run_batch(specs)
    assert isinstance(together[4], ConfigError) and "pd_fl.kd" in str(together[4])
    for spec, run in zip(specs, together, strict=True):
        if isinstance(run, Exception):
            continue
        alone = run_scenario(spec.config_dir, spec.scenario, spec.adrc_overrides, controller=spec.controller,
                             seed=spec.seed, sim_overrides=spec.sim_overrides)
        assert run.controller == alone.controller == spec.controller
        np.testing.assert_array_equal(run.t, alone.t)
        np.testing.assert_array_equal(run.q, alone.q)
        np.testing.assert_array_equal(run.qd, alone.qd)
        np.testing.assert_array_equal(run.tau, alone.tau)
        assert (run.rejected, run.rho) == (alone.rejected, alone.rho)


def test_a_run_that_blows_up_ends_alone_and_its_batch_goes_on(monkeypatch: pytest.MonkeyPatch) -> None:
    # No configuration the checks accept blows the plant up: seed 1's plant starts at a state that cannot step.
    built = offline.make_plant

    def make_plant(params: dict) -> object:
        plant = built(params)
        if params["seed"] == 1:
            plant._x[3] = math.inf
        return plant

    monkeypatch.setattr(offline, "make_plant", make_plant)
    specs = [_spec("pid", 0), _spec("pid", 1), _spec("pid", 2)]
    together = run_batch(specs)
    assert isinstance(together[1], FloatingPointError), together[1]
    with pytest.raises(FloatingPointError) as alone_error:
        run_scenario(CONFIG, "paper_disturbance", controller="pid", seed=1, sim_overrides=specs[1].sim_overrides)
    assert str(alone_error.value) == str(together[1])
    alone = run_scenario(CONFIG, "paper_disturbance", controller="pid", seed=2, sim_overrides=specs[2].sim_overrides)
    np.testing.assert_array_equal(together[2].q, alone.q)


def test_the_studies_batches_give_the_records_of_their_runs_alone() -> None:
    nominal = robustness.sim_params(CONFIG, robustness.SCENARIO)
    variations = robustness.sample_variations(4, 11, float(nominal["physics_dt"]))
    tasks = [{"controller": c, "index": i, "variation": v, "scenario": "paper_nominal", "rate": 20.0,
              "cfg": str(CONFIG)} for c in ("pid", "pid_fl") for i, v in enumerate(variations)]
    assert robustness.run_variations(tasks) == [robustness.run_variation(**t) for t in tasks]
    sweep = [{"scenario": "paper_nominal", "controller": "pd_fl", "rate": 20.0, "rho": rho, "seed": 0, "cfg": None,
              "overrides": {}, "sim_overrides": SHORT} for rho in (0.8, 1.2)]
    drop = "wall_s"
    assert [{k: v for k, v in r.items() if k != drop} for r in experiment.run_tasks_together(sweep)] == \
        [{k: v for k, v in experiment.run_task(**t).items() if k != drop} for t in sweep]


def test_alike_runs_of_a_law_that_stacks_step_as_rows_of_one_controller_to_the_bit() -> None:
    delays = (0.0, 0.013, 0.05)
    specs = [_spec("pid", i, **{"actuators.command_delay_s": d}) for i, d in enumerate(delays)]
    specs.append(_spec("pid_fl", 9))  # another law in the batch: its own loop
    setups = [offline._setup(s) for s in specs]
    laws = offline._laws(setups, stacked=True)
    assert [(rows, law is not None) for rows, law in laws] == [([0, 1, 2], True), ([3], False)]
    for spec, run in zip(specs, run_batch(specs), strict=True):
        alone = run_scenario(spec.config_dir, spec.scenario, controller=spec.controller, seed=spec.seed,
                             sim_overrides=spec.sim_overrides)
        np.testing.assert_array_equal(run.q, alone.q)
        np.testing.assert_array_equal(run.tau, alone.tau)


def test_a_stacked_law_that_meets_a_sample_only_a_run_alone_answers_hands_the_runs_back(
        monkeypatch: pytest.MonkeyPatch) -> None:
    seen = []

    def repeat_at_the_fifth(q: np.ndarray, dq: np.ndarray, last: object, dt: float) -> np.ndarray:
        seen.append(len(seen))
        return np.full(len(q), len(seen) == 5)

    monkeypatch.setattr(offline, "repeat_rows", repeat_at_the_fifth)
    specs = [_spec("pid", i) for i in range(3)]
    together = run_batch(specs)
    assert len(seen) == 5  # the stacked run stopped there; the runs were then stepped each by its loop
    for spec, run in zip(specs, together, strict=True):
        alone = run_scenario(spec.config_dir, spec.scenario, controller="pid", seed=spec.seed,
                             sim_overrides=spec.sim_overrides)
        np.testing.assert_array_equal(run.tau, alone.tau)
