"""The six controllers uwarm ships, as descriptors (uwarm_control.descriptor), with their tuning spaces.

The laws are named by path, so listing them (the launcher's choices, the profiles' files) imports
neither numpy nor the laws. Other packages add theirs through the ``uwarm_control.controllers``
entry points (uwarm_control.registry).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cache

from .descriptor import ControllerDescriptor, TuningSpace, per_joint


def _pd_fl_gains(v: Mapping[str, list[float]]) -> dict[str, list[float]]:
    # kp = omega^2, kd = 2 zeta omega
    return {"pd_fl.kp": [w * w for w in v["omega"]],
            "pd_fl.kd": [2.0 * z * w for z, w in zip(v["zeta"], v["omega"], strict=True)]}


def _csmc_gains(v: Mapping[str, list[float]]) -> dict[str, list[float]]:
    # the layer slope eta = k / phi: inside the layer kd = lambda + eta, kp = lambda eta
    return {"csmc.lambda": v["lambda"], "csmc.k": [e * f for e, f in zip(v["eta"], v["phi"], strict=True)],
            "csmc.phi": v["phi"]}


def pid_gains(prefix: str, v: Mapping[str, list[float]], scale: Sequence[float]) -> dict[str, list[float]]:
    """``prefix.kp``, ``.ki``, ``.kd`` per joint of the error's cubic (s + omega_i)(s^2 + 2 zeta omega s
    + omega^2), Hurwitz on the whole box, times ``scale``: kd = 2 zeta omega + omega_i, kp = omega^2
    + 2 zeta omega omega_i, ki = omega^2 omega_i."""
    kp, ki, kd = [], [], []
    for w, z, wi, m in zip(v["omega"], v["zeta"], v["omega_i"], scale, strict=True):
        kp.append(m * (w * w + 2.0 * z * w * wi))
        ki.append(m * w * w * wi)
        kd.append(m * (2.0 * z * w + wi))
    return {f"{prefix}.kp": kp, f"{prefix}.ki": ki, f"{prefix}.kd": kd}


def _pid_fl_gains(v: Mapping[str, list[float]]) -> dict[str, list[float]]:
    return pid_gains("pid_fl", v, (1.0, 1.0))


def _pid_joint_gains(v: Mapping[str, list[float]]) -> dict[str, list[float]]:
    # PID-FL's poles on the joint's inertia (torque gains = inertia x PID-FL's)
    return pid_gains("pid", v, pid_inertia())


@cache
def pid_inertia() -> tuple[float, ...]:
    """The independent-joint PID's search scale only (the law has no inertia model): M's diagonal of
    the nominal arm at q = 0 (ArmParams' defaults = config/arm.yaml), 0.996 / 0.165 kg m^2."""
    from uwarm_core.model import ArmModel, ArmParams

    return tuple(float(m) for m in ArmModel(ArmParams()).mass_matrix((0.0, 0.0)).diagonal())


_PID_POLES = per_joint((("omega", 0.5, 60.0), ("zeta", 0.2, 5.0), ("omega_i", 0.05, 60.0)))

BUILTIN = (
    ControllerDescriptor(
        "adrc", "uwarm_control.adrc:Adrc", "adrc.yaml",
        "ADRC of config/adrc.yaml: tuned linear ESO and linear law, delay-aware",
        # observer and controller bandwidths [rad/s], the kinds fixed (the delay grid's admissibility
        # leaves little above ~20 rad/s of omega_c, ~500 of omega_o)
        # Damped, not only stable, over 0-30 ms: a loop just stable at the grid's edge (a pole at
        # 0.994, rho 1.333, 30 ms) rang on in the plant as a limit cycle (bench/results/delay.md).
        TuningSpace(per_joint((("eso.omega_o", 5.0, 500.0), ("law.omega_c", 1.0, 30.0))),
                    fixed={"eso.kind": "linear", "law.kind": "linear"}, ringing_max=0.97)),
    # not tuned: its gains are the paper's; its file is adrc.yaml for the shared rho
    ControllerDescriptor(
        "adrc_paper", "uwarm_control.adrc_paper:PaperAdrc", "adrc.yaml",
        "the paper's ADRC: Table 3's gains, nonlinear ESO, fhan; only rho and the arm from the files"),
    ControllerDescriptor(
        "pd_fl", "uwarm_control.model_based:PdFl", "pd_fl.yaml", "feedback-linearized PD on the nominal model",
        TuningSpace(per_joint((("omega", 0.5, 60.0), ("zeta", 0.2, 5.0))), _pd_fl_gains)),
    ControllerDescriptor(
        "csmc", "uwarm_control.model_based:Csmc", "csmc.yaml",
        "continuous sliding-mode control on the nominal model, boundary layer",
        # lambda [1/s], layer slope eta [1/s], layer phi [rad/s]
        TuningSpace(per_joint((("lambda", 0.5, 60.0), ("eta", 0.5, 60.0), ("phi", 0.005, 10.0))), _csmc_gains)),
    ControllerDescriptor(
        "pid_fl", "uwarm_control.integral_laws:PidFl", "pid_fl.yaml",
        "computed torque with integral action and anti-windup",
        TuningSpace(_PID_POLES, _pid_fl_gains)),
    ControllerDescriptor(
        "pid", "uwarm_control.integral_laws:Pid", "pid.yaml",
        "independent-joint PID with gravity and buoyancy feedforward, no inertia model",
        TuningSpace(_PID_POLES, _pid_joint_gains)),
)
