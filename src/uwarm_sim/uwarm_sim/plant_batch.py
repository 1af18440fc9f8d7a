"""B plants stepped as one: the offline studies' many variations of one scenario, a period at a time.

``PlantBatch(plants)`` takes plants that ``make_plant`` built (each its own arm, drives, delay, sensors and
seed) and steps them together: one kernel call a period for all of them (``kernel.rk4_batch``, which runs
``kernel.rk4``, the physics of every plant, on each), the command queue, the sensors and the overload
bookkeeping on arrays of B. Plant b's states and measurements equal those of ``plants[b]`` stepped alone
with the same commands, to the bit (tests/test_plant_batch.py): the same kernel, and the same IEEE
operations, elementwise.

What a batch is for, and what it is not: a control loop that issues one command every period, always
armed (the drives' own hold is never engaged: ``Plant.drive_hold`` is a node's, at a disarm), from plants
that share the physics step, the start time and, when it is deterministic, the disturbance (sampled once
for all). A plant whose state would not be finite stops there: ``failed[b]`` holds its error, the others
go on.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from uwarm_core import kernel as kn
from uwarm_sim.disturbance import NoisyDisturbance
from uwarm_sim.plant import Plant, blow_up_message, finite_pair, integration_error, overload_message
from uwarm_sim.sensors import SensorBatch

log = logging.getLogger("uwarm_sim.plant")  # the single plant's logger: one switch quiets both


def _stacked(arrays: Sequence[np.ndarray]) -> np.ndarray:
    out = np.ascontiguousarray(np.stack(arrays), dtype=float)
    out.setflags(write=False)  # as the single plant's: the kernel only reads them
    return out


class PlantBatch:
    """B plants, one period of ``period_steps`` physics steps per ``step`` (module doc)."""

    def __init__(self, plants: Sequence[Plant], period_steps: int) -> None:
        if not plants:
            raise ValueError("PlantBatch needs at least one plant")
        first = plants[0]
        dt, t0 = first.physics_dt, first._t0
        for p in plants:
            if p.physics_dt != dt or p._t0 != t0 or p._steps != 0:
                raise ValueError("a batch's plants share physics_dt and the start time, and start unstepped")
            if p.drive_hold.any:
                raise ValueError("a batch's plants are armed: no drive holds its own position")
        if period_steps < 1:
            raise ValueError(f"period_steps must be >= 1, got {period_steps}")
        self.plants = list(plants)
        self.B = len(plants)
        self.n = int(period_steps)
        self.physics_dt, self._t0 = dt, t0
        self._k = tuple(_stacked([p._k[i] for p in plants]) for i in range(4))
        self._act = _stacked([p._act for p in plants])
        self.x = np.array([p._x for p in plants])                 # (B, 4) true states
        self._limit = np.array([p._limit for p in plants])        # (B, 2)
        self._continuous = np.array([p._continuous for p in plants])
        self._warn_s = np.array([p.actuators.continuous_warn_s for p in plants])
        delay = np.array([p._delay_steps for p in plants], dtype=np.int64)
        # A command issued at period k acts from step k n + delay: in period k, the first r steps still run
        # the command of period k - m - 1, the rest the command of period k - m (zero torque before the first).
        self._m, self._r = delay // self.n, delay % self.n
        self._rows = np.arange(self.B)
        self._issued = np.zeros((int(self._m.max()) + 2, self.B, 2))  # a ring of the last m + 2 periods' commands
        self.active = np.zeros((self.B, 2))                        # the commands in effect now
        self.period = 0
        self.alive = np.ones(self.B, dtype=bool)
        self.failed: list[Exception | None] = [None] * self.B
        self._over_s = np.zeros((self.B, 2))
        self._warned = np.zeros((self.B, 2), dtype=bool)
        self.overload_warnings: list[list[str]] = [[] for _ in plants]
        self.sensors = SensorBatch.of([p.sensors for p in plants])
        d0 = repr(first.disturbance)
        self._shared_w = all(type(p.disturbance) is not NoisyDisturbance and repr(p.disturbance) == d0 for p in plants)
        self._done = np.zeros(self.B, dtype=np.int64)
        self._progress = np.zeros(self.B, dtype=np.int64)

    @property
    def steps(self) -> int:
        return self.period * self.n

    @property
    def t(self) -> float:
        return self._t0 + self.steps * self.physics_dt

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, dq) of every plant as its sensors report them now, (B, 2) each, new arrays."""
        return self.sensors.measure(self.steps, self.physics_dt, self.x[:, :2], self.x[:, 2:])

    @property
    def applied_torque(self) -> np.ndarray:
        """Every plant's drive torque now (``Plant.applied_torque``), (B, 2)."""
        out = np.empty((self.B, 2))
        kn.applied_batch(self._act, self.active, self.x, out)
        return out

    def step(self, tau_cmd: np.ndarray) -> None:
        """Issue ``tau_cmd`` (B, 2; rows of failed plants ignored) and advance one period.

        A plant given a non-finite command fails with the single plant's ValueError, unstepped."""
        tau = np.asarray(tau_cmd, dtype=float)
        if tau.shape != (self.B, 2):
            raise ValueError(f"tau_cmd has shape {tau.shape}, expected ({self.B}, 2)")
        for b in np.flatnonzero(self.alive & ~np.isfinite(tau).all(axis=1)).tolist():
            try:
                finite_pair(tau[b], "tau_cmd")
            except ValueError as exc:
                self.alive[b], self.failed[b] = False, exc
        k, n, dt = self.period, self.n, self.physics_dt
        ring = self._issued.shape[0]
        self._issued[k % ring] = np.minimum(np.maximum(tau, -self._limit), self._limit)
        # Plant b's command of period k - m_b - 1 (for its first r_b steps) and of k - m_b (after); zero before 0.
        older, newer = k - self._m - 1, k - self._m
        first = np.where((older >= 0)[:, None], self._issued[older % ring, self._rows], 0.0)
        second = np.where((newer >= 0)[:, None], self._issued[newer % ring, self._rows], 0.0)
        switch = self._r  # the step of the period where the newer command takes over (0: at its start)
        W = self._stage_disturbance()
        done, raised = self._integrate(first, second, switch, W)
        # The overload bookkeeping of each segment, as the single plant books it (_advance)
        s1 = np.minimum(done, switch)
        s2 = done - s1
        self._book(first, s1, s1)
        self._book(second, s2, done)
        self.active = np.where((s2 > 0)[:, None], second, np.where((s1 > 0)[:, None], first, self.active))
        for b in np.flatnonzero(self.alive & (done < n)).tolist():
            self.alive[b] = False
            t_next = self._t0 + (self.steps + int(done[b])) * dt + dt
            self.failed[b] = raised.get(b) or FloatingPointError(blow_up_message(t_next, self.x[b]))
        self.period = k + 1

    def _integrate(self, first: np.ndarray, second: np.ndarray, switch: np.ndarray,
                   W: np.ndarray) -> tuple[np.ndarray, dict[int, FloatingPointError]]:
        """The period's physics of every live plant: (steps done per plant, the errors of plants whose
        pure-Python kernel raised, as the single plant words them)."""
        done, progress = self._done, self._progress
        args = (self._t0, self.physics_dt, self.steps, self.n)
        if kn.JIT:  # compiled: a blow-up is a short count, never an exception
            kn.rk4_batch(*self._k, self._act, self.x, first, second, switch, W, self.alive, *args, done, progress)
            return done, {}
        raised: dict[int, FloatingPointError] = {}
        done[:] = 0
        for b in np.flatnonzero(self.alive).tolist():
            one = slice(b, b + 1)
            w = W if W.shape[0] == 1 else W[one]
            try:
                with np.errstate(all="ignore"):  # a blow-up is reported as the plant's failure, not warnings
                    kn.rk4_batch(*(a[one] for a in self._k), self._act[one], self.x[one], first[one], second[one],
                                 switch[one], w, self.alive[one], *args, done[one], progress[one])
            except (ValueError, OverflowError, ZeroDivisionError) as exc:
                k = int(done[b] + progress[b])
                raised[b] = integration_error(self._t0 + (self.steps + k) * self.physics_dt, exc)
                done[b] = k
        return done, raised

    def _stage_disturbance(self) -> np.ndarray:
        """(1 or B, 2 n + 1, 2): the stage disturbance of this period (``Plant._stage_disturbance``'s)."""
        if self._shared_w:
            return self.plants[0]._stage_disturbance(self.n, self.physics_dt, self.steps)[None]
        return np.stack([p._stage_disturbance(self.n, self.physics_dt, self.steps) for p in self.plants])

    def _book(self, cmd: np.ndarray, k: np.ndarray, end: np.ndarray) -> None:
        """Segments of k[b] steps under cmd[b], ending at step ``end[b]`` of the period."""
        ran = (k > 0)[:, None]
        over = ran & (np.abs(cmd) > self._continuous)
        self._over_s = np.where(over, self._over_s + k[:, None] * self.physics_dt,
                                np.where(ran, 0.0, self._over_s))
        new = over & ~self._warned & (self._over_s > self._warn_s[:, None])
        for b, j in zip(*np.nonzero(new), strict=True):
            self._warned[b, j] = True
            p = self.plants[b]
            t = self._t0 + (self.steps + int(end[b])) * self.physics_dt
            msg = overload_message(p, int(j), float(self._over_s[b, j]), float(cmd[b, j]), t)
            self.overload_warnings[b].append(msg)
            log.warning(msg)


class OnePlant:
    """One plant behind ``PlantBatch``'s interface (a batch of one), stepped by ``Plant.step`` itself: a
    single run (``offline.run_scenario``) keeps the single plant's speed."""

    def __init__(self, plant: Plant, period_s: float) -> None:
        self.plant = plant
        self.period_s = period_s
        self.alive = np.ones(1, dtype=bool)
        self.failed: list[Exception | None] = [None]

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        q, dq = self.plant.measure()
        return q[None], dq[None]

    @property
    def applied_torque(self) -> np.ndarray:
        return self.plant.applied_torque[None]

    def step(self, tau_cmd: np.ndarray) -> None:
        if not self.alive[0]:
            return
        try:
            self.plant.step(tau_cmd[0], self.period_s)
        except (FloatingPointError, ValueError) as exc:  # blown up, or a non-finite command: as PlantBatch
            self.alive[0], self.failed[0] = False, exc
