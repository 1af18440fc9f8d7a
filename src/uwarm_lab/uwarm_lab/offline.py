"""Closed-loop runs on the pure cores, no ROS: the lockstep node graph's loop, in one process.

sim_node, reference_node and adrc_node each read their params files and build the plant,
the reference and the control loop from them; ``run_scenario`` builds the same objects from
the same files and feeds them in the same order: each period the plant's measured state and the
reference of its instant go to ``uwarm_control.loop_runner.ControlLoop`` (adrc_node's loop,
and the composed driver's), as the nodes' messages would, and its command steps the plant. So a
lockstep bag and an offline run of one scenario agree to rounding. Tests use that to check the
graph; sweeps use it for speed.

The loop's guard (uwarm_control.guard) is off unless ``adrc_overrides`` turns it on
(``guard.enabled``): the studies and the tuner judge the law itself, not its runtime reaction.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from uwarm_control.base import BatchRefusedError, Controller
from uwarm_control.batched import stack
from uwarm_control.controllers import controller_params
from uwarm_control.loop_runner import ControlLoop
from uwarm_control.reference_sources import Reference, make_analytic
from uwarm_control.repeated_state import repeat_rows
from uwarm_core.config import RATE_KEY, control_rate_hz, load_params, period_ns
from uwarm_core.engagement import ARMED
from uwarm_sim.plant import Plant, make_plant, whole_steps
from uwarm_sim.plant_batch import OnePlant, PlantBatch
from uwarm_sim.scenarios import SCENARIO, sim_node_params

from uwarm_control import registry

JOINTS = ("joint1", "joint2")  # the columns of a Run's arrays, as the metrics name them


@dataclass
class Run:
    t: np.ndarray        # (N+1,) control instants, s
    q: np.ndarray        # (N+1, 2) joint positions at those instants, rad
    qd: np.ndarray       # (N+1, 2) reference positions, rad
    tau: np.ndarray      # (N, 2) commanded torques, N m
    controller: str = "adrc"
    rejected: int = 0    # samples the controller refused (non-finite input)
    rho: float | None = None  # Eq. 18's factor the controller used (the files' when not overridden)

    @property
    def error(self) -> np.ndarray:
        return self.qd - self.q

    def rmse(self, t_from: float = 0.0) -> np.ndarray:
        e = self.error[self.t >= t_from - 1e-12]
        return np.sqrt(np.mean(e * e, axis=0))


def sim_params(config_dir: str | Path, scenario: str, extra_sim_files: Sequence[str | Path] = ()) -> dict[str, Any]:
    """sim_node's parameters for ``scenario`` (arm.yaml, sim.yaml, the scenario, extra files):
    the plant ``run_scenario`` builds before its ``sim_overrides``."""
    return sim_node_params(config_dir, scenario, extra_sim_files)


def run_scenario(config_dir: str | Path, scenario: str, adrc_overrides: Mapping[str, Any] | None = None,
                 extra_sim_files: Sequence[str | Path] = (), *, controller: str = "adrc",
                 controller_config: str | Path | None = None, rate_hz: float | None = None,
                 rho: float | None = None, seed: int | None = None,
                 sim_overrides: Mapping[str, Any] | None = None, on_reference: bool = False) -> Run:
    """Run ``config/scenarios/<scenario>.yaml`` under ``controller`` as the ``sim`` profile would.

    ``adrc_overrides``: controller keys applied last (any controller's, despite the name);
    ``rate_hz``: the control rate of sim, reference and controller alike (default: the
    files', 20 Hz); ``rho``: Eq. 18's inertia factor of the controller's nominal model;
    ``seed``: the simulator's random seed (sim key ``seed``); ``sim_overrides``: sim keys;
    ``on_reference``: the arm starts at rest on the reference's first point (where an engaged run
    meets it after its approach), not at the scenario's own start. Raises what the run raised:
    ConfigError (refused), FloatingPointError (the plant blew up), ValueError (a non-finite command).
    """
    return run_spec(RunSpec(config_dir, scenario, adrc_overrides, tuple(extra_sim_files), controller,
                            controller_config, rate_hz, rho, seed, sim_overrides, on_reference))


@dataclass(frozen=True)
class RunSpec:
    """One run's arguments, as ``run_scenario`` takes them."""
    config_dir: str | Path
    scenario: str
    adrc_overrides: Mapping[str, Any] | None = None
    extra_sim_files: Sequence[str | Path] = ()
    controller: str = "adrc"
    controller_config: str | Path | None = None
    rate_hz: float | None = None
    rho: float | None = None
    seed: int | None = None
    sim_overrides: Mapping[str, Any] | None = None
    on_reference: bool = False


@dataclass
class _Setup:
    """A run built as the sim profile's nodes build it, before its first period."""
    plant: Plant
    loop: ControlLoop
    reference: Reference
    controller: str
    step_ns: int
    steps: int
    shares: tuple[Any, ...]  # what the runs of one batch must have alike: the reference, the clock, the physics step
    guarded: bool  # the loop's guard is on: its runtime reactions are the loop's, run by run


def run_spec(spec: RunSpec) -> Run:
    """The run of ``spec`` alone; raises what it raised (``run_scenario``'s)."""
    result = run_batch([spec])[0]
    if isinstance(result, Exception):
        raise result
    return result


def run_batch(specs: Sequence[RunSpec]) -> list[Run | Exception]:
    """Every run of ``specs``, each a Run or the exception it raised (``run_scenario``'s), in order.

    Runs of one scenario at one rate are stepped together: their plants as one batch
    (``uwarm_sim.plant_batch``), the reference sampled once a period; each has its own control loop.
    A run equals ``run_scenario`` of its spec alone, to the bit (tests/test_offline_batch.py)."""
    results: list[Run | Exception | None] = [None] * len(specs)
    groups: dict[tuple[Any, ...], list[tuple[int, _Setup]]] = {}
    for i, spec in enumerate(specs):
        try:
            setup = _setup(spec)
        except Exception as exc:  # refused before its first period: its answer is that
            results[i] = exc
            continue
        groups.setdefault(setup.shares, []).append((i, setup))
    for members in groups.values():
        try:
            together = _run_together([s for _, s in members], stacked=True)
        except BatchRefusedError:  # a stacked law met a sample only a run alone answers: each with its own loop
            together = _run_together([_setup(specs[i]) for i, _ in members], stacked=False)
        for (i, _), result in zip(members, together, strict=True):
            results[i] = result
    return cast("list[Run | Exception]", results)  # every entry set above


def _setup(spec: RunSpec) -> _Setup:
    registry.descriptor(spec.controller)  # an unknown name is refused as make_controller words it
    cfg = Path(spec.config_dir)
    scen = cfg / "scenarios" / f"{spec.scenario}.yaml"
    p_sim = sim_params(cfg, spec.scenario, spec.extra_sim_files)
    p_sim.update(spec.sim_overrides or {})
    if spec.seed is not None:
        p_sim["seed"] = spec.seed
    p_ref = load_params([cfg / "arm.yaml", cfg / "reference.yaml", scen], "reference_node")
    reference = make_analytic(p_ref)
    if spec.on_reference:
        p_sim["initial_position"], p_sim["initial_velocity"] = reference.sample(0.0)[0].tolist(), [0.0, 0.0]
    overrides = dict(spec.adrc_overrides or {})
    if spec.rho is not None:
        overrides["rho"] = spec.rho
    if spec.rate_hz is not None:
        p_sim[RATE_KEY] = overrides[RATE_KEY] = spec.rate_hz
    p_ctl = controller_params(cfg, spec.controller_config, overrides, scen)

    # The plant, as sim_node builds it.
    step_ns = period_ns(control_rate_hz(p_sim))
    duration_ns = round(SCENARIO["duration_s"].read(p_sim) * 1e9)
    plant = make_plant(p_sim)
    # The reference and the loop, as reference_node and adrc_node build them (the sim profile's
    # exact matching: one clock stamps states and references); the plant armed from the start.
    loop = ControlLoop({**p_ctl, "controller": spec.controller, "reference_sync": "exact",
                        "guard.enabled": overrides.get("guard.enabled", False)},
                       on_event=_quiet, warm_up=False, hosted=(spec.controller,))
    loop.on_engagement(ARMED, 1, "offline run")
    steps = -(-duration_ns // step_ns)  # states at k = 0..steps, as the lockstep sim publishes
    shares = (repr(sorted(p_ref.items())), step_ns, steps, plant.physics_dt, plant.t)
    return _Setup(plant, loop, reference, spec.controller, step_ns, steps, shares,
                  bool(overrides.get("guard.enabled", False)))


def _laws(setups: Sequence[_Setup], stacked: bool) -> list[tuple[list[int], Controller | None]]:
    """The runs' laws: (rows, one controller stepping them: ``uwarm_control.batched.stack``) for alike runs of
    a law that stacks, ([b], None) for a run its own ControlLoop steps."""
    by_name: dict[str, list[int]] = {}
    for b, s in enumerate(setups):
        by_name.setdefault(s.controller if stacked and not s.guarded else f"#{b}", []).append(b)
    out: list[tuple[list[int], Controller | None]] = []
    for rows in by_name.values():
        law = stack([setups[b].loop.controller for b in rows]) if len(rows) > 1 else None
        out += [(rows, law)] if law is not None else [([b], None) for b in rows]
    return out


def _run_together(setups: Sequence[_Setup], stacked: bool = True) -> list[Run | Exception]:
    """The runs of ``setups`` (one reference, one clock), a period at a time: the loop the offline run is.
    ``stacked``: alike runs of one law step as rows of one controller (BatchRefusedError when one cannot)."""
    first = setups[0]
    step_ns, steps, reference = first.step_ns, first.steps, first.reference
    try:
        n = whole_steps(step_ns / 1e9, first.plant.physics_dt)
    except ValueError as exc:  # every plant of the group would refuse its first step so
        return [exc] * len(setups)
    plants = PlantBatch([s.plant for s in setups], n) if len(setups) > 1 else OnePlant(first.plant, step_ns / 1e9)
    loops = [s.loop for s in setups]
    B = len(setups)
    t = np.arange(steps + 1) * step_ns / 1e9
    q = np.zeros((B, steps + 1, 2))
    qd = np.zeros((steps + 1, 2))
    tau = np.zeros((B, steps, 2))
    errors: list[Exception | None] = [None] * B
    laws = _laws(setups, stacked)
    single = [rows[0] for rows, law in laws if law is None]
    last: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for k in range(steps + 1):
        q_meas, dq_meas = plants.measure()  # what sim_node publishes on /joint_states
        q[:, k] = q_meas
        stamp = k * step_ns
        ref = reference.sample(stamp / 1e9)
        qd[k] = ref[0]
        if k == steps:
            break
        applied = plants.applied_torque  # effort: the applied torque
        for rows, law in laws:
            if law is None:
                continue
            # ControlLoop's path for a run armed from the start: reset where the arm is at the first state,
            # then the law each period (a repeated state, held by the loop's RepeatGate, is a run's alone)
            qb, dqb = q_meas[rows], dq_meas[rows]
            if k == 0:
                law.reset(qb)
            elif repeat_rows(qb, dqb, last[id(law)], law.dt).any():
                raise BatchRefusedError(f"{law.name}: a repeated state")
            last[id(law)] = (qb, dqb)
            tau[rows, k] = law.update(qb, dqb, ref[0], ref[1], ref[2], applied=applied[rows])
        for b in single:
            if not plants.alive[b]:
                continue
            # The plant's and the reference's values are in the loop's joint order, and finite (the plant
            # stops before a state is not): no message to match by name.
            try:
                loops[b].take_reference(stamp, ref)
                cmd = loops[b].take_state(stamp, q_meas[b], dq_meas[b], applied[b], stamp)
            except Exception as exc:  # this run's bug ends this run, not the batch
                errors[b], plants.alive[b] = exc, False
                continue
            # No answer only after the guard's disarm (guard.reaction: disarm): no torque from then on.
            tau[b, k] = cmd.effort if cmd is not None else 0.0
        plants.step(tau[:, k])
    out: list[Run | Exception] = []
    for b, loop in enumerate(loops):
        err = errors[b] or plants.failed[b]
        ctrl = loop.controller
        out.append(err if err is not None else
                   Run(t=t, q=q[b], qd=qd.copy(), tau=tau[b], controller=setups[b].controller,
                       rejected=ctrl.rejected, rho=getattr(ctrl, "rho", None)))
    return out


def _quiet(level: str, text: str) -> None:
    """The loop's log lines are a node's (arming, the controller chosen): a sweep's thousands of runs
    have nothing to say in them."""
