"""The simulated arm: state, actuators, disturbance, sensors and fixed-step RK4.

``make_plant(params)`` builds the whole plant from a scenario's flat params (what
``load_params([arm.yaml, sim.yaml, scenario], "sim_node")`` returns); sim_node and the offline
loop both use it, so they simulate the same plant.
"""

from __future__ import annotations

import copy
import logging
import math
import threading
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from uwarm_core.model import ARM, ArmModel, ArmParams
from uwarm_core.params import Param, ParamGroup

from uwarm_core import kernel as kn
from uwarm_sim.actuators import ACTUATORS, Actuators
from uwarm_sim.disturbance import DISTURBANCE, Disturbance, NoDisturbance, make_disturbance
from uwarm_sim.drive_hold import DriveHold
from uwarm_sim.sensors import SENSORS, SensorConfig, Sensors

log = logging.getLogger(__name__)

# Durations within this fraction of a physics step of a whole number of steps are accepted
# (0.05 / 0.001 is 50.000000000000007 in floating point).
_STEP_TOLERANCE = 1e-6


def finite_pair(x: Any, name: str) -> tuple[float, float]:
    try:
        a, b = x
        a, b = float(a), float(b)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be 2 numbers, got {x!r}") from exc
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return a, b


class Plant:
    """Arm + actuators + disturbance + sensors, integrated with classic RK4 at ``physics_dt``.

    A command is saturated to the torque limits and reaches the drives after the actuators'
    command delay (the previous command acts until then; zero torque before the first). At every
    RK4 stage the drive torque is derated by the speed limit, gear friction opposes the motion
    and the disturbance w(t) is added (Eq. 1: tau + w). A joint in ``drive_hold`` (its drive's own
    position hold: a quick stop) takes that loop's torque at every physics step instead of the
    command. The true state is ``q``/``dq``;
    ``measure()`` is what the rig's sensors report. Without ``actuators``/``sensors``: ideal
    drives (saturation only, no delay) and exact measurements.
    """

    def __init__(self, model: ArmModel, physics_dt: float = 1e-3, disturbance: Disturbance | None = None,
                 q0: Any = (0.0, 0.0), dq0: Any = (0.0, 0.0), t0: float = 0.0,
                 actuators: Actuators | None = None, sensors: Sensors | None = None) -> None:
        if not (math.isfinite(physics_dt) and physics_dt > 0.0):
            raise ValueError(f"physics_dt must be a positive finite number, got {physics_dt!r}")
        self.model = model
        self.physics_dt = float(physics_dt)
        self.disturbance: Disturbance = disturbance if disturbance is not None else NoDisturbance()
        self._zeros: dict[int, np.ndarray] = {}    # W of a period of n steps without a disturbance
        self.actuators = actuators if actuators is not None else Actuators()
        self.actuators.check_step(model, self.physics_dt)
        self.sensors = sensors if sensors is not None else Sensors()
        self._act = self.actuators.kernel_params(model)
        self._delay_steps = round(self.actuators.command_delay_s / self.physics_dt)
        self._limit = tuple(model.torque_limit.tolist())
        self._continuous = tuple(model.continuous_torque.tolist())
        self._k = (model.kernel_params, model.strip_r, model.strip_drag, model.strip_inertia)
        act = self.actuators
        self.drive_hold = DriveHold(act.hold_stiffness, act.hold_damping, act.hold_integral_s, self._limit)
        self.overload_warnings: list[str] = []
        self.reset(q0, dq0, t0)

    def reset(self, q0: Any, dq0: Any = (0.0, 0.0), t0: float = 0.0) -> None:
        q = finite_pair(q0, "q0")
        dq = finite_pair(dq0, "dq0")
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0!r}")
        self._x = np.array((*q, *dq), dtype=float)
        self._t0 = float(t0)
        self._steps = 0  # time = t0 + steps * dt, so no drift from summing dt
        self._active = (0.0, 0.0)      # the (saturated) command the drives apply now
        self._commanded = (0.0, 0.0)   # the last command issued
        self._pending: deque[tuple[int, tuple[float, float]]] = deque()  # (effective step, command)
        self._over_s = [0.0, 0.0]
        self._warned = [False, False]
        self._progress = np.zeros(1, dtype=np.int64)
        for j in range(2):
            self.drive_hold.release(j)
        self.sensors.reset()
        self._external = tuple(np.asarray(self.disturbance(self._t0), dtype=float).tolist())

    # ----------------------------------------------------------------- state
    @property
    def t(self) -> float:
        return self._t0 + self._steps * self.physics_dt

    @property
    def q(self) -> np.ndarray:
        """True joint positions [rad]."""
        return self._x[:2].copy()

    @property
    def dq(self) -> np.ndarray:
        """True joint velocities [rad/s]."""
        return self._x[2:].copy()

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, dq) as the rig's sensors report them now (what /joint_states publishes)."""
        return self.sensors.measure(self._steps, self.physics_dt, self._x[:2], self._x[2:])  # Sensors copies

    @property
    def commanded_torque(self) -> np.ndarray:
        """The last command issued, saturated [N m] (it acts after the command delay)."""
        return np.array(self._commanded)

    @property
    def applied_torque(self) -> np.ndarray:
        """The drives' output torque now: the command in effect (after the delay), saturated and
        speed-derated at the current velocity; gear friction not subtracted [N m]."""
        return np.array([kn.motor_torque(self._act, j, self._active[j], float(self._x[2 + j])) for j in range(2)])

    @property
    def friction_torque(self) -> np.ndarray:
        """Gear friction at the current velocity (it opposes the motion) [N m]."""
        return np.array([kn.friction(self._act, j, float(self._x[2 + j])) for j in range(2)])

    @property
    def external_torque(self) -> np.ndarray:
        """Disturbance at the current time (last RK4 stage) [N m]."""
        return np.array(self._external)

    @property
    def acceleration(self) -> np.ndarray:
        """True q'' now, with the torque in effect over the last step and w(t) [rad/s^2]."""
        x = self._x
        return np.array(kn.stage(*self._k, self._act, float(x[0]), float(x[1]), float(x[2]), float(x[3]),
                                *self._active, *self._external, self.t))

    @property
    def total_disturbance(self) -> np.ndarray:
        """f = q'' - M(q)^-1 applied_torque: the total disturbance each joint's ESO sees under
        exact decoupling (M^-1 (w - C q' - D q' - G - friction)) [rad/s^2]."""
        return self.acceleration - np.linalg.solve(self.model.mass_matrix(self._x[:2]), self.applied_torque)

    # ----------------------------------------------------------------- stepping
    def step(self, tau_cmd: Any, duration: float) -> None:
        """Issue ``tau_cmd`` and advance ``duration`` seconds, a whole number of physics steps.

        ValueError for a non-finite command (state and queue untouched) or a duration that is
        not a multiple of physics_dt; FloatingPointError (state left at the last finite value)
        if the integration blows up.
        """
        tau1, tau2 = finite_pair(tau_cmd, "tau_cmd")
        dt = self.physics_dt
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be a finite non-negative number, got {duration!r}")
        n = whole_steps(duration, dt)
        lim1, lim2 = self._limit
        cmd = (min(max(tau1, -lim1), lim1), min(max(tau2, -lim2), lim2))
        self._commanded = cmd
        self._pending.append((self._steps + self._delay_steps, cmd))
        if n == 0:
            return

        W = self._stage_disturbance(n, dt)
        done = 0
        try:
            while done < n:
                pending = self._pending
                while pending and pending[0][0] <= self._steps:
                    self._active = pending.popleft()[1]
                seg = min(n - done, pending[0][0] - self._steps) if pending else n - done
                if self.drive_hold.any:  # the drives' own loop: its torque anew at every physics step
                    self._active = self._held(self._active, dt)
                    seg = 1
                progress = self._progress
                progress[0] = 0
                a1, a2 = self._active
                if kn.JIT:  # compiled: no numpy warnings to silence (the Python kernel's floats are numpy's)
                    k = kn.rk4(*self._k, self._act, self._x, a1, a2, W, 2 * done, self._t0, dt, self._steps, seg,
                               progress)
                else:
                    with np.errstate(all="ignore"):  # a blow-up is reported as an exception, not warnings
                        k = kn.rk4(*self._k, self._act, self._x, a1, a2, W, 2 * done, self._t0, dt, self._steps,
                                   seg, progress)
                self._advance(k, W[2 * (done + k)])
                done += k
                if k < seg:
                    raise FloatingPointError(blow_up_message(self.t + dt, self._x))
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            # Pure-Python kernel: math.sin(inf) raises ValueError: a blown-up state, not a bad argument
            self._advance(int(self._progress[0]), W[2 * (done + int(self._progress[0]))])
            raise integration_error(self.t, exc) from exc

    def _stage_disturbance(self, n: int, dt: float, steps: int | None = None) -> np.ndarray:
        """The disturbance at every stage time of the next n steps (from step ``steps``, default now), in
        one call: row 2i at step i's start, 2i + 1 at its midpoint (the end of step i is the start of
        step i + 1)."""
        w = self.disturbance
        if type(w) is NoDisturbance:  # the same zeros every period (the kernel only reads W)
            zeros = self._zeros.get(n)
            if zeros is None:
                zeros = self._zeros[n] = np.zeros((2 * n + 1, 2))
            return zeros
        times = np.empty(2 * n + 1)
        kn.stage_times(self._t0, dt, self._steps if steps is None else steps, n, times)
        sample = getattr(w, "sample", None)
        with np.errstate(all="ignore"):
            if sample is not None:
                return np.ascontiguousarray(sample(times), dtype=float)
            return np.array([np.asarray(w(t), dtype=float) for t in times.tolist()])

    def _held(self, active: tuple[float, float], dt: float) -> tuple[float, float]:
        """``active`` with each held joint's torque replaced by its drive's hold loop's, now."""
        h, x = self.drive_hold, self._x
        a0, a1 = (h.torque(j, float(x[j]), float(x[2 + j]), dt) if h.engaged(j) else active[j] for j in range(2))
        return a0, a1

    def _advance(self, k: int, w_end: np.ndarray) -> None:
        """Book k completed physics steps under the active command."""
        if k <= 0:
            return
        self._steps += k
        self._external = tuple(w_end.tolist())
        for j in range(2):
            if abs(self._active[j]) > self._continuous[j]:
                self._over_s[j] += k * self.physics_dt
                if self._over_s[j] > self.actuators.continuous_warn_s and not self._warned[j]:
                    self._warned[j] = True
                    msg = overload_message(self, j, self._over_s[j], self._active[j], self.t)
                    self.overload_warnings.append(msg)
                    log.warning(msg)
            else:
                self._over_s[j] = 0.0


def whole_steps(duration: float, dt: float) -> int:
    """``duration`` in physics steps of ``dt``; ValueError when it is not a whole number of them."""
    n = round(duration / dt)
    if abs(duration / dt - n) > _STEP_TOLERANCE:
        raise ValueError(f"duration {duration!r} s is not a whole number of physics steps of {dt!r} s")
    return n


def integration_error(t: float, exc: Exception) -> FloatingPointError:
    """The pure-Python kernel raised (math.sin(inf) is a ValueError): a blown-up state, not a bad argument."""
    return FloatingPointError(f"plant integration failed at t = {t:.6f} s: {exc}")


def blow_up_message(t_next: float, x: np.ndarray) -> str:
    """A plant's integration stopped before a state that would not be finite (``x``: the last finite one)."""
    return (f"plant state became non-finite at t = {t_next:.6f} s (last finite q = {x[:2].tolist()}, "
            f"dq = {x[2:].tolist()})")


def overload_message(plant: Plant, j: int, over_s: float, torque: float, t: float) -> str:
    """Joint j of ``plant`` has run above its allowable continuous torque for ``over_s`` seconds."""
    return (f"{plant.model.joint_names[j]} ({plant.actuators.models[j]}): |torque| above the allowable "
            f"continuous {plant._continuous[j]:g} N m for {over_s:.2f} s (now {torque:.2f} N m at t = {t:.2f} s); "
            "the real drive would overheat")


PLANT = ParamGroup("the plant (uwarm_sim.plant.make_plant)", (
    Param("physics_dt", "float", 1e-3, "the RK4 step; divides the control period [s]", lo=1e-5, hi=0.01),
    Param("initial_position", "floats", (0.0, 0.0), "the arm's pose at t = 0 (and on its stand) [rad]",
          lo=-2 * math.pi, hi=2 * math.pi, n=2),
    Param("initial_velocity", "floats", (0.0, 0.0), "joint velocities at t = 0 [rad/s]", lo=-10.0, hi=10.0, n=2),
    Param("seed", "int", 0, "seeds every random stream of the plant (disturbance and sensor noise)", lo=0),
))
# Everything make_plant reads: the arm and the water, the drives, the sensors, the disturbance.
PLANT_GROUPS = (PLANT, ARM, ACTUATORS, SENSORS, DISTURBANCE)


def make_plant(params: Mapping[str, Any]) -> Plant:
    """The plant of a scenario from its flat params: ``arm.*``/``water.*`` (the model, waves
    included), ``actuators.*``, ``sensors.*``, ``disturbance.*``, ``physics_dt``,
    ``initial_position``, ``initial_velocity`` and ``seed`` (one integer: the disturbance noise and
    the sensor noise get independent streams spawned from it, so the same seed gives the same
    run). Other keys (the node's) are ignored; unknown keys inside those sections are refused."""
    model = ArmModel(ArmParams.from_params(params))
    physics_dt = PLANT["physics_dt"].read(params)
    noise_seq, sensor_seq = np.random.SeedSequence(PLANT["seed"].read(params)).spawn(2)
    return Plant(model, physics_dt=physics_dt,
                 disturbance=make_disturbance(params, np.random.default_rng(noise_seq)),
                 q0=PLANT["initial_position"].read(params),
                 dq0=PLANT["initial_velocity"].read(params),
                 actuators=Actuators.from_params(params),
                 sensors=Sensors(SensorConfig.from_params(params), np.random.default_rng(sensor_seq)))


def warm_up(plant: Plant) -> threading.Thread:
    """A thread (not yet started) that runs a period of a copy of ``plant``, taken now, so numba compiles or
    loads its physics (~1 s of CPU on a process's first step) while the node goes on starting:
    topics, the pty, the bus. Copy before anything else steps the plant; start when the node's
    hardware is up. A first step at the arming would stall the loop past the command deadline;
    one that comes during the warm-up waits in numba for the same code."""
    # The kernel's coefficient arrays are read-only, and numba specializes on that flag: shared, not
    # copied (a copy is writable), so the warm-up compiles what the plant's own first step calls.
    clone = copy.deepcopy(plant, {id(a): a for a in (*plant._k, plant._act)})

    def first_period() -> None:  # what a node calls each period: a step, then the torque it reports
        clone.step(np.zeros(2), clone.physics_dt)
        _ = clone.applied_torque

    return threading.Thread(target=first_period, name="uwarm-warm-up", daemon=True)
