"""One tuning procedure for every controller: same cases, cost, budget and seed.

    python -m uwarm_lab.tuning [--controllers adrc,pd_fl,csmc,pid_fl,pid] [--seed 1] [--write]
    python -m uwarm_lab.tuning --controllers adrc --delay-known S [--set eso.order=4] [--write]
    uwarm experiment tune ...                       (the same)

Procedure (identical for each controller, only the gains searched differ):

- **Cases**: ``paper_nominal`` (Eq. 17, no external disturbance) and ``paper_disturbance``
  (Eq. 17 with Eq. 19's torques on both joints), each at the paper's model-error set
  rho = 0.7, 1.0, 1.3 (Eq. 18), at 20 Hz, the plant as config/ describes it (friction, speed
  limit, 5 ms command delay) with the 14-bit encoder quantization on (``SIM_OVERRIDES``); and a
  **training set** of ``N_TRAIN`` plant variations drawn as the robustness study draws them
  (``robustness.sample_variations``: rho, friction x0.5-2, command delay 0-30 ms, encoder noise,
  current, payload) with seed ``TRAIN_SEED``, which the study's validations never use
  (``VALIDATION_SEEDS``: held out). Every run goes through ``offline.run_batch`` (the loop the
  lockstep graph runs; a candidate's runs stepped as batches). ``pool_waves`` stays out: a held-out scenario.
- **Cost**: the mean over all runs of ``sum_j RMSE_j(t >= 3 s) + W_TV sum_j TV_j``, with TV
  the torque total variation (N m) and ``W_TV = 1e-5`` rad per N m (a chattering loop pays
  ~0.1 rad, a smooth one ~1e-3: smoothness breaks ties without hiding error), plus
  ``FAIL_PENALTY`` for every training run the robustness study's rules call failed (a limit
  cycle, saturation: ``robustness.classify``), some 50 times a good run's cost. Each run's cost is
  in the record.
- **Admissible gains**: the controller must accept them (stable at the rate, base.py / adrc.py
  checks) at rho = 0.7, 1.0 and 1.3 with a 2.5 % margin (``RHO_ADMISSIBLE``), and at each of
  these its linearized loop must hold every command delay of ``DELAY_GRID_S`` (0-30 ms:
  ``margins.holds``, the minimum delay margin) with its oscillatory poles inside the tuning
  space's ``ringing_max`` (ADRC: 0.97, as a loop merely stable there rang on in the plant; the
  baselines: stable only, bench/results/tuning_damping.md says why); otherwise ``J = INADMISSIBLE`` (24: above any
  admissible gains' cost, so poor gains still beat refused ones). A run whose plant blows up
  costs ``PENALTY`` (10).
  Gains that only work on the nominal plant are not a result: tuned on it alone, the ADRC
  limit-cycled in one variation in five (bench/results/robustness.md's history).
- **Search**: in log10 of the gains, within the controller's tuning space (its descriptor's ``tuning``,
  uwarm_control.builtin_laws for uwarm's own: bounds are physical). scipy's
  differential evolution, population = a seeded Latin hypercube of ``POPULATION`` points,
  ``GENERATIONS`` generations, no polishing, no early stop (tol = 0): exactly
  ``POPULATION * (GENERATIONS + 1)`` evaluations per controller, on all cores (the population of a
  generation is evaluated in parallel, ``updating='deferred'``, on dask.distributed: a
  LocalCluster of ``--workers`` processes, or ``--scheduler ADDRESS``; uwarm_lab.distributed).
  The result does not depend on where the evaluations ran: each is a deterministic function of
  its gains.
- **Seed** 1: a re-run reproduces the gains (deterministic simulator, seeded optimizer).
  Written gains are rounded to 4 significant digits; the record in config/tuned/NAME.json holds
  the cost of every run, the training and held-out sets, the margins of the written gains
  (``margins.summary``), the run count, the wall time and the unrounded optimum.
- ``adrc_paper`` is not tuned: it is the paper's Table 3.
- **A commissioned delay** (``--delay-known S``): the same procedure for an arm whose delay is known
  to within ``robustness.DELAY_TOLERANCE_S`` (5 ms): every run's controller is told S
  (``loop.command_delay_s``), the cases' plant has S, the training variations draw the plant's delay
  within S +- 5 ms (``robustness.delay_range``; all else as the study's), and the delay grid is
  S +- 5 ms. ``--set KEY=VALUE`` fixes further keys (e.g. ``eso.order=4``), ``--model FILE`` gives the
  controllers ``uwarm identify``'s overlay (the identified model and friction) in every run. ``--write``
  then writes one params overlay, ``config/commissioned/NAME_<S in ms>ms.yaml``: the delay and the
  model's keys for every node, the gains for adrc_node (load it as the profiles' ``model``, in place
  of identify's), with the record beside it, and leaves the controller's file alone: the default
  gains stay the ones for a delay nobody knows.

``--write`` puts the gains into the controller's file (its descriptor's: config/adrc.yaml, pd_fl.yaml,
csmc.yaml, pid_fl.yaml, pid.yaml for uwarm's own) in place (the value of each tuned key's line;
comments stay), which adrc_node, the offline loop and ``make_controller`` all read.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc
from uwarm_control.base import COMMAND_DELAY
from uwarm_control.controllers import controller_params, make_controller
from uwarm_control.descriptor import TuningSpace
from uwarm_control.margins import controller_margins, holds, summary
from uwarm_core.config import ConfigError, period_s
from uwarm_core.paths import config_dir

from uwarm_control import registry

from . import robustness
from .distributed import cluster, mapper
from .offline import RunSpec, run_batch, sim_params
from .overrides import key_values, model_overrides
from .tuned_files import write, write_commissioned

SCENARIOS = ("paper_nominal", "paper_disturbance")
RATE_HZ = 20.0
# The rig's measurement: 14-bit encoder quantization on (config/sim.yaml's sensors block;
# paper_nominal keeps the paper's exact states by default). Friction, speed limit and the
# 5 ms command delay are the scenario's own (config/arm.yaml actuators).
SIM_OVERRIDES: dict[str, Any] = {"sensors.enabled": True}
T_SETTLE = 3.0
W_TV = 1e-5  # rad per N m of torque total variation
PENALTY = 10.0
RHO_SET = (0.7, 1.0, 1.3)
CASES: tuple[tuple[str, float], ...] = tuple((sc, rho) for sc in SCENARIOS for rho in RHO_SET)
# Checked during the search: the set widened by ~2.5 %, so that rounding the written gains to
# SIG_DIGITS cannot push an optimum on the stability edge out of RHO_SET.
RHO_ADMISSIBLE = (0.68, 1.0, 1.333)
# The training set: plant variations drawn as the robustness study draws them (rho, friction, delay
# 0-30 ms, encoders, current, payload), from a seed the study's validations never use.
TRAIN_SEED = 101
N_TRAIN = 40
VALIDATION_SEEDS = (0, 7)  # `uwarm experiment robustness --seed S`: held out
FAIL_PENALTY = 2.0  # a run the study counts as failed (limit cycle, saturation): ~50x a good run's cost
# Gains refused, or whose loop does not hold the delays: worse than any admissible gains, whose runs
# cost at most PENALTY + FAIL_PENALTY each (else a search prefers refused gains to poor ones).
INADMISSIBLE = 2.0 * (PENALTY + FAIL_PENALTY)
# The minimum delay margin: the linearized loop holds every delay on this grid, at each rho of the set,
# with every oscillatory pole inside the tuning space's ringing_max (sampled.ringing_radius; ADRC's
# 0.97: a ringing dies by 1/e in ~33 periods, 1.6 s).
DELAY_STEP_S = 0.0025
DELAY_GRID_S = tuple(float(d) for d in np.arange(0.0, 0.0301, DELAY_STEP_S))
POPULATION = 16
GENERATIONS = 12  # -> 208 evaluations (9568 plant runs) per controller
SEED = 1
SIG_DIGITS = 4

def space_of(controller: str) -> TuningSpace:
    """The controller's tuning space (its descriptor's); refused for a law that is not tuned."""
    space = registry.descriptor(controller).tuning
    if space is None:
        raise ConfigError(f"controller {controller!r} is not tuned (no tuning space); "
                          f"tunable: {list(registry.tuned())}")
    return space


def variables_at(controller: str, x: Sequence[float]) -> dict[str, list[float]]:
    """Log10 search vector -> the space's variables {name: [joint1, joint2]}."""
    out: dict[str, list[float]] = {}
    for (name, j, _lo, _hi), xi in zip(space_of(controller).variables, x, strict=True):
        out.setdefault(name, [0.0, 0.0])[j] = float(10.0 ** xi)
    return out


def gains_from_x(controller: str, x: Sequence[float]) -> dict[str, list[float]]:
    """Log10 search vector -> config keys {key: [joint1, joint2]} (the fixed keys left out)."""
    space = space_of(controller)
    v = variables_at(controller, x)
    return space.gains(v) if space.gains is not None else v


def delay_grid(known: float | None) -> tuple[float, ...]:
    """The delays the linearized loop must hold: ``DELAY_GRID_S`` (0-30 ms), or a known delay's
    +- ``robustness.DELAY_TOLERANCE_S`` in the same steps."""
    if known is None:
        return DELAY_GRID_S
    lo, hi = robustness.delay_range(known)
    return tuple(float(d) for d in np.arange(lo, hi + 1e-9, DELAY_STEP_S))


def round_sig(v: float, digits: int = SIG_DIGITS) -> float:
    return float(f"{v:.{digits}g}")


@dataclass
class Objective:
    """Picklable cost function for one controller (the worker processes rebuild nothing else)."""

    controller: str
    cfg: str
    n_train: int = N_TRAIN
    train_seed: int = TRAIN_SEED
    delay_known: float | None = None  # a commissioned delay (module doc); None: unknown, 0-30 ms
    fixed: Mapping[str, Any] | None = None  # keys fixed on top of the space's (``--set``)

    def overrides(self, x: Sequence[float]) -> dict[str, Any]:
        return {**self.fixed_keys(), **gains_from_x(self.controller, x)}

    def fixed_keys(self) -> dict[str, Any]:
        """The keys every run carries besides the searched gains: the space's fixed ones, ``--set``'s
        and a known delay."""
        known = {} if self.delay_known is None else {COMMAND_DELAY.name: self.delay_known}
        return {**space_of(self.controller).fixed, **(self.fixed or {}), **known}

    def sim_overrides(self) -> dict[str, Any]:
        """The cases' plant: the rig's encoder, and a known delay's plant delay."""
        known = {} if self.delay_known is None else {"actuators.command_delay_s": self.delay_known}
        return {**SIM_OVERRIDES, **known}

    def admissible(self, ov: Mapping[str, Any], rho_set: Sequence[float] = RHO_ADMISSIBLE,
                   delays: Sequence[float] | None = None) -> bool:
        """Accepted at every rho of the set, and at each its linearized loop holds every plant delay
        of ``delays`` (default: ``delay_grid``): the minimum delay margin, over the model errors the
        study draws."""
        delays = delay_grid(self.delay_known) if delays is None else delays
        params = controller_params(Path(self.cfg), None, ov)
        try:
            ctrls = [make_controller(self.controller, {**params, "rho": rho}, period_s(RATE_HZ)) for rho in rho_set]
        except ConfigError:
            return False
        return all(holds(c, delays, space_of(self.controller).ringing_max) for c in ctrls)

    def variations(self, nominal: Mapping[str, Any]) -> list[dict[str, float]]:
        return robustness.sample_variations(self.n_train, self.train_seed, float(nominal.get("physics_dt", 1e-3)),
                                            robustness.delay_range(self.delay_known))

    def _cost(self, run: Any) -> float:
        tv = np.sum(np.abs(np.diff(run.tau, axis=0)), axis=0)
        j = float(np.sum(run.rmse(T_SETTLE)) + W_TV * np.sum(tv))
        return min(j, PENALTY) if math.isfinite(j) else PENALTY

    def case_costs(self, ov: Mapping[str, Any]) -> list[float]:
        """The cost of each of ``CASES``, then of each training variation (PENALTY where the plant
        blew up or refused the gains; FAIL_PENALTY more where the study's rules call a run failed).
        The runs are stepped as batches (``offline.run_batch``): each as it would be alone."""
        nominal = sim_params(Path(self.cfg), robustness.SCENARIO)
        limit = robustness.torque_limit(nominal)
        variations = self.variations(nominal)
        specs = [RunSpec(self.cfg, scenario, ov, controller=self.controller, rate_hz=RATE_HZ, rho=rho,
                         sim_overrides=self.sim_overrides()) for scenario, rho in CASES]
        specs += [robustness.variation_spec(Path(self.cfg), robustness.SCENARIO, self.controller, i, v, RATE_HZ,
                                            nominal, ov) for i, v in enumerate(variations)]
        out = []
        for k, run in enumerate(run_batch(specs)):
            if isinstance(run, (FloatingPointError, ConfigError)):
                out.append(PENALTY)
            elif isinstance(run, Exception):
                raise run  # a bug, not a cost
            elif k < len(CASES):
                out.append(self._cost(run))
            else:
                failure, _ = robustness.classify(run, limit)
                out.append(self._cost(run) + (FAIL_PENALTY if failure else 0.0))
        return out

    def cost_of(self, ov: Mapping[str, Any]) -> float:
        if not self.admissible(ov):
            return INADMISSIBLE
        return float(np.mean(self.case_costs(ov)))

    def __call__(self, x: np.ndarray) -> float:
        return self.cost_of(self.overrides(x))


@contextlib.contextmanager
def _quiet_plant() -> Iterator[None]:
    """The plant's overheating warning is for a run someone reads, not for each of thousands of
    trial gains: silenced during a search (forked workers inherit the level), then restored."""
    plant_log = logging.getLogger("uwarm_sim.plant")
    level = plant_log.level
    plant_log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        plant_log.setLevel(level)


def tune(controller: str, cfg: Path | None = None, seed: int = SEED, workers: int | None = None,
         population: int = POPULATION, generations: int = GENERATIONS, *, scheduler: str | None = None,
         client: Any = None, n_train: int = N_TRAIN, delay_known: float | None = None,
         fixed: Mapping[str, Any] | None = None, model: Path | None = None) -> dict[str, Any]:
    """Run the procedure for one controller; returns the record (gains rounded). The population
    is evaluated on ``client``, else on the cluster ``scheduler`` names (None: a LocalCluster
    of ``workers`` processes; ``serial``: this process). ``n_train``: the training set's size
    (the procedure's is ``N_TRAIN``; a smaller one only for a quick check of the machinery);
    ``delay_known``, ``fixed``, ``model``: a commissioned delay, keys fixed by ``--set`` and an overlay
    of ``uwarm identify`` for the controllers (module doc)."""
    model_keys = model_overrides(model)
    fixed = {**model_keys, **(fixed or {})}
    cfg = cfg or config_dir()
    space = space_of(controller)
    lo = np.log10([v.lo for v in space.variables])
    hi = np.log10([v.hi for v in space.variables])
    init = qmc.scale(qmc.LatinHypercube(d=len(space.variables), seed=seed).random(population), lo, hi)
    objective = Objective(controller, str(cfg), n_train=n_train, delay_known=delay_known, fixed=fixed)
    workers = workers or os.cpu_count() or 1
    start = time.perf_counter()
    with _quiet_plant(), contextlib.nullcontext(client) if client is not None else cluster(scheduler, workers) as cl:
        res = differential_evolution(objective, list(zip(lo, hi, strict=True)), init=init, maxiter=generations,
                                     seed=seed, polish=False, tol=0.0, atol=0.0, updating="deferred",
                                     workers=mapper(cl), mutation=(0.5, 1.0), recombination=0.7)
        if cl is not None:
            workers = len(cl.scheduler_info(n_workers=-1)["workers"])
    wall = time.perf_counter() - start
    best = gains_from_x(controller, res.x)
    rounded = {k: [round_sig(v) for v in vals] for k, vals in best.items()}
    written = {**objective.fixed_keys(), **rounded}
    ok = objective.admissible(written, RHO_SET)
    with _quiet_plant():
        per_case = objective.case_costs(written) if ok else [PENALTY] * (len(CASES) + objective.n_train)
    params = controller_params(Path(cfg), None, written)
    margins = summary(controller_margins(make_controller(controller, params, period_s(RATE_HZ)))) if ok else \
        {"stable": False}
    nominal_cases = per_case[:len(CASES)]
    lo, hi = robustness.delay_range(delay_known)
    grid = delay_grid(delay_known)
    return {
        "controller": controller,
        "cases": [{"scenario": sc, "rho": rho, "cost": round(c, 6)} for (sc, rho), c in zip(CASES, nominal_cases,
                                                                                            strict=True)],
        "delay_known_s": delay_known,
        "training": {"distribution": "uwarm_lab.robustness.sample_variations (the study's, delay "
                                     f"{1e3 * lo:g}-{1e3 * hi:g} ms)", "seed": objective.train_seed,
                     "n": objective.n_train, "failed_run_penalty": FAIL_PENALTY,
                     "costs": [round(c, 6) for c in per_case[len(CASES):]],
                     "penalized": sum(c >= FAIL_PENALTY for c in per_case[len(CASES):])},
        "held_out": [f"uwarm experiment robustness --n 200 --seed {s}" +
                     ("" if delay_known is None else f" --delay-known {delay_known:g} --model FILE")
                     for s in VALIDATION_SEEDS],
        "margins": margins,
        "rate_hz": RATE_HZ,
        "sim_overrides": objective.sim_overrides(),
        "cost": f"mean over the cases and the training variations of sum_j RMSE_j(t >= {T_SETTLE:g} s) + "
                f"{W_TV:g} * sum_j TV_j, + {FAIL_PENALTY:g} for a run the robustness study counts as failed",
        "admissible": f"accepted at rho in {list(RHO_SET)}, and there its linearized loop stable, its oscillatory "
                      f"poles inside radius {space.ringing_max:g}, at every delay of {1e3 * grid[0]:g}-"
                      f"{1e3 * grid[-1]:g} ms, "
                      f"else cost {INADMISSIBLE:g}",
        "optimizer": {"method": "scipy.optimize.differential_evolution", "init": "LatinHypercube",
                      "population": population, "generations": generations, "seed": seed,
                      "mutation": [0.5, 1.0], "recombination": 0.7, "polish": False, "tol": 0.0},
        "bounds": {f"{k}[{j}]": [a, b] for k, j, a, b in space.variables},
        "variables": {k: [round_sig(x) for x in v] for k, v in variables_at(controller, res.x).items()},
        "fixed": objective.fixed_keys(),
        "evaluations": int(res.nfev),
        "wall_s": round(wall, 1),
        "workers": workers,
        "best_cost": float(res.fun),
        "best_unrounded": best,
        "gains": rounded,
        "cost_of_written_gains": float(np.mean(per_case)),
        **({"model": {"file": str(model), "keys": model_keys}} if model is not None else {}),
    }


def _source_version(cfg: Path) -> str:
    try:
        return subprocess.run(["git", "-C", str(cfg), "describe", "--always", "--dirty"], capture_output=True,
                              text=True, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uwarm experiment tune", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controllers", default=",".join(registry.tuned()))
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--workers", type=int, default=None, help="LocalCluster processes (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running dask scheduler (tcp://host:8786); 'serial': in this process; "
                        "default: a LocalCluster")
    p.add_argument("--config-dir", type=Path, default=None)
    p.add_argument("--delay-known", type=float, default=None, metavar="S",
                   help="tune for a commissioned delay S known to +-5 ms (module doc); --write writes an overlay")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a key fixed during the search")
    p.add_argument("--model", type=Path, default=None, metavar="FILE",
                   help="uwarm identify's overlay: the controllers' model and friction during the search (with "
                        "--delay-known, carried into the written overlay)")
    p.add_argument("--write", action="store_true", help="write the gains into config/ (and config/tuned/)")
    argv = list(sys.argv[1:] if argv is None else argv)
    ns = p.parse_args(argv)
    cfg = ns.config_dir or config_dir()
    names = [x.strip() for x in ns.controllers.split(",") if x.strip()]
    bad = [x for x in names if x not in registry.tuned()]
    if bad:
        print(f"tuning: no search space for {bad}; tunable: {list(registry.tuned())}", file=sys.stderr)
        return 2
    if ns.delay_known is not None:
        robustness.delay_range(ns.delay_known)  # out of range: refused before any run
    command = "python -m uwarm_lab.tuning " + " ".join(argv)
    for name in names:
        rec = tune(name, cfg, ns.seed, ns.workers, scheduler=ns.scheduler, delay_known=ns.delay_known,
                   fixed=key_values(ns.set), model=ns.model)
        rec["source_version"] = _source_version(cfg)
        print(f"{name}: cost {rec['best_cost']:.5f} (written gains {rec['cost_of_written_gains']:.5f}), "
              f"{rec['evaluations']} runs in {rec['wall_s']} s: {rec['gains']}", flush=True)
        if ns.write and rec["best_cost"] >= INADMISSIBLE:
            print(f"  not written: no admissible gains in the box (every evaluation cost {INADMISSIBLE:g})")
        elif ns.write and ns.delay_known is not None:
            print(f"  wrote {write_commissioned(rec, cfg, command)} (and its .json)")
        elif ns.write:
            print(f"  wrote {registry.descriptor(name).config_text} and {write(rec, cfg)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
