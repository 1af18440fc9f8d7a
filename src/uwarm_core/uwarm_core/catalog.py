"""The actuators' catalog data, once: Harmonic Drive FHA-C mini with integrated CANopen drive. Pure.

Source: Harmonic Drive FHA-C mini series catalog (FHA-14C-100, FHA-11C-100; both gear ratio
100:1). Which joint carries which is our assumption (the paper does not say): the larger
actuator on joint 1, where the gravity load is (config/arm.yaml). config/arm.yaml and
config/driver.yaml repeat these numbers as the user-facing settings; the code's defaults and
the drives' unit conversions take them from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Actuator:
    model: str
    gear_ratio: int
    peak_torque_nm: float         # maximum torque (the arm's torque_limit)
    continuous_torque_nm: float   # allowable continuous torque (CiA 402 0x6076, the per-mille base)
    rotor_inertia: float          # kg m^2, output side (the catalog's lower value)
    encoder_counts_per_rev: int   # output-side absolute encoder, 14 bit
    max_speed_rad_s: float        # maximum output speed (FHA-C mini manual: 60 r/min at ratio 100)


_MAX_SPEED = 60.0 * 2.0 * math.pi / 60.0  # 60 r/min
FHA_14C_100 = Actuator("FHA-14C-100", 100, 28.0, 6.8, 0.20, 16384, _MAX_SPEED)
FHA_11C_100 = Actuator("FHA-11C-100", 100, 11.0, 4.2, 0.067, 16384, _MAX_SPEED)

ARM = (FHA_14C_100, FHA_11C_100)  # joint 1, joint 2

PEAK_TORQUE_NM = tuple(a.peak_torque_nm for a in ARM)
CONTINUOUS_TORQUE_NM = tuple(a.continuous_torque_nm for a in ARM)
ROTOR_INERTIA = tuple(a.rotor_inertia for a in ARM)
MAX_SPEED_RAD_S = tuple(a.max_speed_rad_s for a in ARM)
COUNTS_PER_REV = FHA_14C_100.encoder_counts_per_rev  # both joints' encoders
