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
from typing import Any

import numpy as np
from uwarm_control.controllers import controller_params
from uwarm_control.loop_runner import ControlLoop
from uwarm_control.reference_sources import make_analytic
from uwarm_core.config import RATE_KEY, control_rate_hz, load_params, period_ns
from uwarm_core.engagement import ARMED
from uwarm_sim.plant import make_plant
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
    meets it after its approach), not at the scenario's own start.
    """
    registry.descriptor(controller)  # an unknown name is refused as make_controller words it
    cfg = Path(config_dir)
    scen = cfg / "scenarios" / f"{scenario}.yaml"
    p_sim = sim_params(cfg, scenario, extra_sim_files)
    p_sim.update(sim_overrides or {})
    if seed is not None:
        p_sim["seed"] = seed
    p_ref = load_params([cfg / "arm.yaml", cfg / "reference.yaml", scen], "reference_node")
    reference = make_analytic(p_ref)
    if on_reference:
        p_sim["initial_position"], p_sim["initial_velocity"] = reference.sample(0.0)[0].tolist(), [0.0, 0.0]
    overrides = dict(adrc_overrides or {})
    if rho is not None:
        overrides["rho"] = rho
    if rate_hz is not None:
        p_sim[RATE_KEY] = overrides[RATE_KEY] = rate_hz
    p_ctl = controller_params(cfg, controller_config, overrides, scen)

    # The plant, as sim_node builds it.
    step_ns = period_ns(control_rate_hz(p_sim))
    period = step_ns / 1e9
    duration_ns = round(SCENARIO["duration_s"].read(p_sim) * 1e9)
    plant = make_plant(p_sim)
    # The reference and the loop, as reference_node and adrc_node build them (the sim profile's
    # exact matching: one clock stamps states and references); the plant armed from the start.
    loop = ControlLoop({**p_ctl, "controller": controller, "reference_sync": "exact",
                        "guard.enabled": overrides.get("guard.enabled", False)},
                       on_event=_quiet, warm_up=False, hosted=(controller,))
    loop.on_engagement(ARMED, 1, "offline run")

    steps = -(-duration_ns // step_ns)  # states at k = 0..steps, as the lockstep sim publishes
    t = np.arange(steps + 1) * step_ns / 1e9
    q = np.zeros((steps + 1, 2))
    qd = np.zeros((steps + 1, 2))
    tau = np.zeros((steps, 2))
    for k in range(steps + 1):
        q_meas, dq_meas = plant.measure()  # what sim_node publishes on /joint_states
        q[k] = q_meas
        stamp = k * step_ns
        ref = reference.sample(stamp / 1e9)
        qd[k] = ref[0]
        if k == steps:
            break
        # The plant's and the reference's values are in the loop's joint order, and finite (the plant
        # raises before a state is not): no message to match by name.
        loop.take_reference(stamp, ref)
        cmd = loop.take_state(stamp, q_meas, dq_meas, plant.applied_torque, stamp)  # effort: the applied torque
        # No answer only after the guard's disarm (guard.reaction: disarm): no torque from then on.
        tau[k] = cmd.effort if cmd is not None else 0.0
        plant.step(tau[k], period)
    ctrl = loop.controller
    return Run(t=t, q=q, qd=qd, tau=tau, controller=controller, rejected=ctrl.rejected,
               rho=getattr(ctrl, "rho", None))


def _quiet(level: str, text: str) -> None:
    """The loop's log lines are a node's (arming, the controller chosen): a sweep's thousands of runs
    have nothing to say in them."""
