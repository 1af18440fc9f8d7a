"""The excitation trajectory for identification: a finite Fourier series per joint (Swevers, Ganseman,
Tukel, De Schutter, Van Brussel 1997, "Optimal robot excitation and identification", IEEE T-RA 13(5)).

    dq_j(t) = sum_l a_jl cos(l wf t) + b_jl sin(l wf t)               l = 1..L, wf = 2 pi / period_s
    q_j(t)  = q0_j + sum_l (a_jl sin(l wf t) - b_jl cos(l wf t)) / (l wf)

Periodic with zero mean velocity, so whole periods can be averaged and the run ends where it began.
``reference.kind: fourier`` (keys ``reference.fourier.*``) is a reference like Eq. 17: it runs in
sim, HIL and on the rig and starts at engagement through uwarm_control.engaged_reference.

``optimize`` chooses the coefficients once, offline: minimum condition number of the identification
regressor (uwarm_core.identified, columns scaled to unit norm so the parameters' units do not
count), stacked over one period's samples, within the joint limits the planner uses
(``reference.planned.joint_limits.*``, ``velocity_limit``, ``acceleration_limit``: the same keys,
set for the run in config/scenarios/commissioning.yaml) and starting at rest (dq(0) = ddq(0) = 0,
so the lockstep sim's start pose is q(0) at rest). Seeded multi-start SLSQP (scipy.optimize).
Regenerate the committed coefficients with

    python -m uwarm_control.excitation config/scenarios/commissioning.yaml

which prints the scenario's ``fourier:`` values and the start pose.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from uwarm_core.config import ConfigError, load_params
from uwarm_core.identified import regressor
from uwarm_core.model import ArmParams
from uwarm_core.params import Param, ParamGroup

F = "reference.fourier."
_HARMONICS = 5
FOURIER = ParamGroup("the Fourier excitation (uwarm_control.excitation, reference.kind fourier)", (
    Param(F + "period_s", "float", 10.0, "the fundamental period [s]", lo=0.1, hi=1e4),
    Param(F + "harmonics", "int", _HARMONICS, "harmonics L per joint (the a/b lists' length)", lo=1, hi=50),
    Param(F + "offset", "floats", (0.0, 0.0), "q0: each joint's mean position [rad]", lo=-2 * math.pi,
          hi=2 * math.pi, n=2),
    *(Param(F + f"{c}{j}", "floats", (0.0,) * _HARMONICS, f"joint {j}'s {'cos' if c == 'a' else 'sin'} "
            f"coefficients of the velocity, harmonic 1..L [rad/s]", lo=-100.0, hi=100.0, n=_HARMONICS)
      for j in (1, 2) for c in ("a", "b")),
), "Fourier excitation", (F,))


@dataclass(frozen=True)
class FourierReference:
    """``sample(t) -> (q, dq, ddq)`` of the series; ``a``, ``b``: (2, L) velocity coefficients [rad/s]."""

    period: float
    offset: np.ndarray
    a: np.ndarray
    b: np.ndarray

    @property
    def omega(self) -> np.ndarray:
        return 2.0 * math.pi / self.period * np.arange(1, self.a.shape[1] + 1)

    def sample_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at times ``t`` (shape (N,)), each (N, 2)."""
        w = self.omega
        wt = np.multiply.outer(np.asarray(t, dtype=float), w)  # (N, L)
        s, c = np.sin(wt), np.cos(wt)
        q = self.offset + (s @ (self.a / w).T) - (c @ (self.b / w).T)
        dq = c @ self.a.T + s @ self.b.T
        ddq = -s @ (self.a * w).T + c @ (self.b * w).T
        return q, dq, ddq

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = self.sample_many(np.array([t]))
        return q[0], dq[0], ddq[0]

    def to_params(self) -> dict[str, Any]:
        out: dict[str, Any] = {F + "period_s": self.period, F + "harmonics": self.a.shape[1],
                               F + "offset": self.offset.tolist()}
        for j in range(2):
            out[F + f"a{j + 1}"], out[F + f"b{j + 1}"] = self.a[j].tolist(), self.b[j].tolist()
        return out


def fourier_reference(params: Mapping[str, Any]) -> FourierReference:
    """From flat keys ``reference.fourier.*`` (ConfigError naming the key)."""
    FOURIER.check_known(params)
    n = FOURIER[F + "harmonics"].read(params)
    coeff = {k: np.array(FOURIER[F + k].read(params, n=n)) for k in ("a1", "b1", "a2", "b2")}
    return FourierReference(FOURIER[F + "period_s"].read(params), np.array(FOURIER[F + "offset"].read(params)),
                            np.vstack((coeff["a1"], coeff["a2"])), np.vstack((coeff["b1"], coeff["b2"])))


@dataclass(frozen=True)
class Limits:
    """The excitation's bounds, from the planner's keys (uwarm_control.planning)."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    @staticmethod
    def from_params(params: Mapping[str, Any]) -> Limits:
        from .planning import PLANNER, P, torque_acceleration_limit

        arm = ArmParams.from_params(params)
        acc = PLANNER[P + "acceleration_limit"].read(params)
        acc = torque_acceleration_limit(arm) if acc is None else acc
        return Limits(np.array(PLANNER[P + "joint_limits.lower"].read(params)),
                      np.array(PLANNER[P + "joint_limits.upper"].read(params)),
                      np.array(PLANNER[P + "velocity_limit"].read(params)), np.broadcast_to(acc, (2,)).astype(float))


def condition(ref: FourierReference, arm: ArmParams, velocity_scale: Any, samples: int = 200) -> float:
    """cond of the column-scaled regressor stacked over ``samples`` points of one period."""
    t = np.arange(samples) * ref.period / samples
    W = regressor(*ref.sample_many(t), arm, velocity_scale).reshape(-1, regressor(
        np.zeros(2), np.zeros(2), np.zeros(2), arm, velocity_scale).shape[1])
    norms = np.linalg.norm(W, axis=0)
    if np.any(norms == 0.0):
        return math.inf
    return float(np.linalg.cond(W / norms))


def _unpack(x: np.ndarray, period: float, n: int) -> FourierReference:
    return FourierReference(period, x[:2], x[2:2 + 2 * n].reshape(2, n), x[2 + 2 * n:].reshape(2, n))


def optimize(params: Mapping[str, Any], seed: int = 0, starts: int = 6, samples: int = 200,
             check_points: int = 400) -> tuple[FourierReference, float]:
    """The coefficients of least regressor condition within ``Limits.from_params(params)`` at rest at
    t = 0, period and L from ``reference.fourier.*``; w_s from ``actuators.friction_velocity_scale``."""
    from scipy.optimize import minimize

    period = FOURIER[F + "period_s"].read(params)
    n = FOURIER[F + "harmonics"].read(params)
    lim = Limits.from_params(params)
    arm = ArmParams.from_params({k: v for k, v in params.items() if k.startswith(("arm.", "water."))})
    ws = params.get("actuators.friction_velocity_scale", (0.02, 0.02))
    tc = np.arange(check_points) * period / check_points
    mid, half = 0.5 * (lim.lower + lim.upper), 0.5 * (lim.upper - lim.lower)

    def cost(x: np.ndarray) -> float:
        return math.log(condition(_unpack(x, period, n), arm, ws, samples))

    def bounds(x: np.ndarray) -> np.ndarray:
        q, dq, ddq = _unpack(x, period, n).sample_many(tc)
        return np.concatenate(((half - np.abs(q - mid)).ravel(), (lim.velocity - np.abs(dq)).ravel(),
                               (lim.acceleration - np.abs(ddq)).ravel()))

    def at_rest(x: np.ndarray) -> np.ndarray:
        ref = _unpack(x, period, n)
        return np.concatenate((ref.a.sum(axis=1), ref.b @ np.arange(1, n + 1)))

    rng = np.random.default_rng(seed)
    best: tuple[float, np.ndarray] | None = None
    for _ in range(starts):
        scale = 0.3 * lim.velocity.min() / n
        x0 = np.concatenate((mid + 0.2 * half * rng.uniform(-1, 1, 2), rng.normal(0.0, scale, 4 * n)))
        res = minimize(cost, x0, method="SLSQP", constraints=(
            {"type": "ineq", "fun": bounds}, {"type": "eq", "fun": at_rest}), options={"maxiter": 200})
        feasible = np.all(bounds(res.x) >= -1e-6) and np.all(np.abs(at_rest(res.x)) < 1e-6)
        if feasible and (best is None or res.fun < best[0]):
            best = (float(res.fun), res.x)
    if best is None:
        raise ConfigError("no feasible excitation found within the limits (reference.planned.joint_limits.*, "
                          "velocity_limit, acceleration_limit): widen them or shorten reference.fourier.period_s")
    return _unpack(best[1], period, n), math.exp(best[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Optimize the Fourier excitation of a scenario and print its keys.")
    ap.add_argument("scenario", help="the scenario file (its limits, period and harmonics are used)")
    ap.add_argument("--arm", default=None, help="arm params file (default: config/arm.yaml beside config/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--starts", type=int, default=6)
    ns = ap.parse_args(argv)
    from pathlib import Path

    scen = Path(ns.scenario)
    arm = Path(ns.arm) if ns.arm else scen.resolve().parents[1] / "arm.yaml"
    params = {**load_params([arm, scen], "reference_node"), **{
        k: v for k, v in load_params([arm, scen], "sim_node").items() if k.startswith("actuators.")}}
    ref, cond = optimize(params, ns.seed, ns.starts)
    np.set_printoptions(precision=6)
    print(f"# condition number {cond:.3f} (seed {ns.seed}, {ns.starts} starts)")
    print(f"initial_position: [{ref.offset[0] - (ref.b[0] / ref.omega).sum():.6f}, "
          f"{ref.offset[1] - (ref.b[1] / ref.omega).sum():.6f}]")
    for key, value in ref.to_params().items():
        text = f"[{', '.join(f'{v:.6f}' for v in value)}]" if isinstance(value, list) else value
        print(f"{key.removeprefix(F)}: {text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
