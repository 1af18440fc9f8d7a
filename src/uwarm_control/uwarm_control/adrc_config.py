"""The ADRC's configuration: its keys declared once (``ADRC``), Table 3's gains, the 20 Hz defaults,
and ``AdrcConfig``, the validated gains the law (``uwarm_control.adrc.Adrc``) is built from.

The code's defaults are the paper's ADRC (preset ``adrc_paper``); config/adrc.yaml holds the tuned
linear variant and the measurements behind each default.
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from uwarm_core.params import Param, ParamGroup

from .base import RHO
from .eso import ORDERS, check_eso

MODES = ("td", "direct")
VELOCITY_SOURCES = ("eso", "measured")
ESO_KINDS = ("nonlinear", "linear")
LAW_KINDS = ("fhan", "linear")

# Table 3 (joint 1, joint 2); also in config/adrc.yaml, keep both in step.
TABLE3: dict[str, tuple[float, ...]] = {
    "td.r": (10.0, 10.0),
    "eso.b1": (2000.0, 2000.0),
    "eso.b2": (1290.0, 1936.0),
    "eso.b3": (1200.0, 780.0),
    "eso.delta": (0.03, 0.03),
    "nlsef.r1": (100.0, 100.0),
    "nlsef.h1": (0.01, 0.01),
    "nlsef.c": (2.7, 1.3),
}
# Defaults measured in closed loop (see config/adrc.yaml for the numbers behind them).
DEFAULT_SUBSTEPS = 10
DEFAULT_KD_DT_MAX = 1.0
DEFAULT_MODE = "direct"
DEFAULT_FEEDFORWARD = True
DEFAULT_VELOCITY = "measured"
# The code's defaults are the paper's ADRC (preset ``adrc_paper``); config/adrc.yaml holds the
# tuned linear variant. Bandwidth defaults only matter with kind linear (assumption: a
# moderate start, the tuned values live in the config file).
DEFAULT_ESO_KIND = "nonlinear"
DEFAULT_LAW_KIND = "fhan"
DEFAULT_OMEGA_O = (40.0, 40.0)
DEFAULT_ESO_ORDER = 3
DEFAULT_OMEGA_C = (8.0, 8.0)

_MAX_SUBSTEPS = 1000


def _gain(key: str, text: str, default: tuple[float, ...] | None = None, hi: float = math.inf) -> Param:
    """A per-joint gain > 0 (Table 3's by default); settable while the node runs."""
    return Param(key, "floats", default or TABLE3[key], text, lo=0.0, hi=hi, lo_open=True, n=2, read_only=False)


def _choice(key: str, default: str, choices: tuple[str, ...], text: str) -> Param:
    return Param(key, "str", default, text, choices=choices, read_only=False)


ADRC = ParamGroup("ADRC (uwarm_control.adrc_config.AdrcConfig)", (
    _gain("td.r", "TD speed factor r, Eq. 7 (td mode)"),
    Param("td.h", "float", 0.01, "the paper's TD step; informational, the TD is exact at the rate [s]", lo=0.0,
          lo_open=True, read_only=False),
    _gain("eso.b1", "nonlinear ESO gain beta1, Eq. 11"),
    _gain("eso.b2", "nonlinear ESO gain beta2, Eq. 11"),
    _gain("eso.b3", "nonlinear ESO gain beta3, Eq. 11"),
    Param("eso.alpha", "floats", (1.0, 0.5, 0.25), "fal exponents alpha1..3 of the nonlinear ESO", lo=0.0, hi=1.0,
          lo_open=True, n=3, read_only=False),
    _gain("eso.delta", "fal's linear zone delta of the nonlinear ESO"),
    Param("eso.substeps", "int", DEFAULT_SUBSTEPS, "backward-Euler sub-steps of the nonlinear ESO per period",
          lo=1, hi=_MAX_SUBSTEPS, read_only=False),
    _gain("nlsef.r1", "fhan's r1, Eqs. 14-15"),
    _gain("nlsef.h1", "fhan's precision factor h1 (raised where the rate needs it: kd_dt_max)"),
    Param("nlsef.kd_dt_max", "float", DEFAULT_KD_DT_MAX, "caps fhan's linear-zone kd dt: h1 >= 2 c dt / kd_dt_max "
          "(.inf: Table 3's h1)", lo=0.0, lo_open=True, read_only=False),
    _gain("nlsef.c", "fhan's damping factor c"),
    _choice("nlsef.velocity", DEFAULT_VELOCITY, VELOCITY_SOURCES, "the law's velocity: the ESO's z2 (the "
            "paper) or the measured one"),
    RHO,
    _choice("reference.mode", DEFAULT_MODE, MODES, "td: the TD filters qd; direct: qd, dqd of the reference"),
    Param("reference.feedforward", "bool", DEFAULT_FEEDFORWARD, "add the reference's acceleration to u",
          read_only=False),
    _choice("eso.kind", DEFAULT_ESO_KIND, ESO_KINDS, "nonlinear: Eq. 11; linear: the bandwidth LESO"),
    _gain("eso.omega_o", "linear ESO bandwidth [rad/s]", DEFAULT_OMEGA_O, 1e5),
    Param("eso.order", "int", DEFAULT_ESO_ORDER, "linear ESO states: 3 (q, q', f) or 4 (+ the disturbance's rate)",
          lo=min(ORDERS), hi=max(ORDERS), read_only=False),
    _choice("law.kind", DEFAULT_LAW_KIND, LAW_KINDS, "fhan: the paper's NLSEF; linear: PD by bandwidth"),
    _gain("law.omega_c", "linear law's bandwidth [rad/s]", DEFAULT_OMEGA_C, 1e5),
), "ADRC", ("td.", "eso.", "nlsef.", "law."))


@dataclass(frozen=True)
class AdrcConfig:
    """Validated ADRC gains; per-joint values are tuples of length n."""

    td_r: tuple[float, ...] = TABLE3["td.r"]
    td_h: float = ADRC["td.h"].default  # paper's Euler step for the TD; informational (the TD is exact at dt)
    eso_b1: tuple[float, ...] = TABLE3["eso.b1"]
    eso_b2: tuple[float, ...] = TABLE3["eso.b2"]
    eso_b3: tuple[float, ...] = TABLE3["eso.b3"]
    eso_alpha: tuple[float, float, float] = ADRC["eso.alpha"].default
    eso_delta: tuple[float, ...] = TABLE3["eso.delta"]
    eso_substeps: int = DEFAULT_SUBSTEPS
    nlsef_r1: tuple[float, ...] = TABLE3["nlsef.r1"]
    nlsef_h1: tuple[float, ...] = TABLE3["nlsef.h1"]
    nlsef_kd_dt_max: float = DEFAULT_KD_DT_MAX
    nlsef_c: tuple[float, ...] = TABLE3["nlsef.c"]
    nlsef_velocity: str = DEFAULT_VELOCITY
    rho: float = RHO.default
    reference_mode: str = DEFAULT_MODE
    reference_feedforward: bool = DEFAULT_FEEDFORWARD
    eso_kind: str = DEFAULT_ESO_KIND
    eso_omega_o: tuple[float, ...] = DEFAULT_OMEGA_O
    eso_order: int = DEFAULT_ESO_ORDER
    law_kind: str = DEFAULT_LAW_KIND
    law_omega_c: tuple[float, ...] = DEFAULT_OMEGA_C
    n: int = field(default=2, repr=False)

    def __post_init__(self) -> None:
        # Continuous-time observer stability does not depend on the rate: check it here, so
        # a bad file fails at load; the rate-dependent checks run in Adrc(..., dt).
        if self.eso_kind == "nonlinear":
            check_eso(self.eso_b1, self.eso_b2, self.eso_b3, self.eso_alpha, self.eso_delta)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], n: int = 2) -> AdrcConfig:
        """From flat dotted keys (``td.r``, ``eso.b1``, ...); missing keys take the defaults.

        Unknown keys under ``td.``, ``eso.``, ``nlsef.``, ``law.`` are refused (a typo in a gain name
        must not pass silently); other keys belong to the node and are ignored here.
        """
        # rclpy hands double arrays over as array.array; the getters expect YAML lists.
        params = {k: (v.tolist() if isinstance(v, (array.array, np.ndarray)) else v)
                  for k, v in params.items()}
        ADRC.check_known(params)
        fields: dict[str, Any] = {}
        for p in ADRC:  # per joint: n of them (another n: each default's first entry n times)
            x = p.read(params, n=n if p.n == 2 else None)
            fields[p.name.replace(".", "_")] = tuple(x) if isinstance(x, list) else x
        return cls(**fields, n=n)

    def effective_h1(self, dt: float) -> np.ndarray:
        """fhan's precision factor actually used: ``max(h1, 2 c dt / nlsef.kd_dt_max)``.

        Inside its linear zone fhan(e1, c e2, r1, h1) is a PD with ``kp = 1/h1^2`` and
        ``kd = 2c/h1``. A PD sampled at dt on a double integrator is unstable for
        ``kd dt >= 2`` (Jury), and then fhan chatters bang-bang between +-r1; Table 3's
        h1 = 0.01 with c = 2.7 gives kd dt = 27 at 20 Hz. The rule caps kd dt and leaves h1
        untouched where it is already slow enough (e.g. at 1 kHz); ``kd_dt_max = .inf``
        restores Table 3's h1 at any rate.
        """
        floor = 2.0 * np.asarray(self.nlsef_c) * dt / self.nlsef_kd_dt_max
        return np.maximum(np.asarray(self.nlsef_h1), floor)
