"""The plant's equations, once: scalar kernels that numba compiles (the same source runs as Python).

Everything the arm does per RK4 stage lives here, on flat float64 arrays that ``ArmModel`` and
``Actuators`` build from config:

- ``mass``, ``rigid_cdq``, ``gravity``: the closed-form M(q), C(q, q') q', G(q) (model.py
  derives the coefficients).
- ``flow``: the water velocity and acceleration at a point: uniform current plus linear (Airy)
  waves, with Wheeler stretching or plain linear theory near the free surface.
- ``hydro``: strip-theory generalized forces (Morison drag on the relative flow, Froude-Krylov
  plus added-mass inertia of the flow acceleration, the added-mass velocity product).
- ``motor_torque``, ``friction``: the actuator's torque-speed envelope and gear friction
  (``coulomb_viscous``, the friction law the controllers' feedforward shares).
- ``rk4``: classic RK4 over n physics steps with a held drive command; ``rk4_batch``: it for B plants.
- ``fal_eso``: the paper's observer (Eq. 11) over a period, for uwarm_control.eso.Eso: a controller's
  arithmetic, here so that a study's thousands of observers run compiled.

``UWARM_SIM_JIT=0`` (read at import) runs the identical source as plain Python: the reference
path tests compare the compiled kernel with; ``interpret()`` does the same for one process.
Compiled code is cached beside the module; numba is imported at the first kernel call
(``_compile``), not with this module. Call kernels as ``kernel.NAME(...)``: a name imported
before that first call would stay the Python wrapper.
"""

from __future__ import annotations

import functools
import importlib.util
import math
import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

# numba is pinned in requirements/python.txt; without it, plain Python.
JIT = os.environ.get("UWARM_SIM_JIT", "1") != "0" and importlib.util.find_spec("numba") is not None
_KERNELS: list[str] = []  # the decorated kernels' names, swapped for their dispatchers by _compile
_COMPILE_LOCK = threading.Lock()


def _compile() -> None:
    """Every kernel becomes its numba dispatcher, at once, so that kernels calling kernels compile
    against dispatchers. Deferred to the first call: importing numba costs ~0.6 s of a start-up, and
    a node that never computes with the model (driver_node) need not pay it.
    Thread-safe: a warm-up thread (uwarm_sim.plant.warm_up) may be doing it."""
    with _COMPILE_LOCK:
        if not JIT:
            return  # interpret() came first
        from numba import njit

        g = globals()
        # error_model="numpy": x/0 gives inf/nan like the Python floats' blow-up the plant detects
        compiled = {name: njit(cache=True, nogil=True, error_model="numpy")(g[name].__wrapped__)
                    for name in _KERNELS if hasattr(g[name], "__wrapped__")}
        g.update(compiled)  # one step: no thread sees some kernels compiled and others not


def interpret() -> None:
    """Run every kernel as plain Python in this process, from now on (no numba import).

    For a node that evaluates the model at most a few times per control period (the controller,
    the reference): there numba's start-up, ~0.7 s of CPU, costs
    more than the ~35 us per period the Python source takes (docs/decisions.md, "Start-up")."""
    global JIT
    g = globals()
    for name in _KERNELS:
        fn = g[name]
        g[name] = getattr(fn, "py_func", None) or getattr(fn, "__wrapped__", fn)
    JIT = False


def _kernel(fn: Callable[..., Any]) -> Callable[..., Any]:
    if not JIT:
        return fn
    _KERNELS.append(fn.__name__)

    @functools.wraps(fn)
    def first_call(*args: Any) -> Any:
        _compile()
        return globals()[fn.__name__](*args)
    return first_call


# ---------------------------------------------------------------- parameter vector layout
# Model vector P (ArmModel.kernel_params): M = [[m11, m12], [m12, m22]] with
# m11 = M11_0 + M11_1 c2 + M11_2 c2^2, m12 = M12_0 + M12_1 c2, m22 = M22.
P3, A1, M11_0, M11_1, M11_2, M12_0, M12_1, M22 = 0, 1, 2, 3, 4, 5, 6, 7
K1, K2, GX, GY = 8, 9, 10, 11          # potential coefficients and unit gravity direction
AM0, AM1 = 12, 13                      # added-mass moments of link 2: sum m_a dr, sum m_a r dr
CX, CY = 14, 15                        # uniform current, base frame, m/s
DRAG, WAVES, WHEELER = 16, 17, 18      # switches (0.0 / 1.0)
AMP, OMEGA, KX, WAVENUM = 19, 20, 21, 22  # H/2, 2 pi f, k cos(heading), k
DEPTH, JOINT1_DEPTH, PHASE = 23, 24, 25
COS_HEADING, SIN_HEADING, INV_SINH_KD = 26, 27, 28
UPX, UPY, HX, HY = 29, 30, 31, 32      # unit "up" (= -gravity) and in-plane horizontal, base frame
N_P = 33

# Actuator vector ACT (Actuators.kernel_params), per joint j in (0, 1): entry 2 k + j.
LIM, WMAX, BAND, COULOMB, VISCOUS, VSCALE = 0, 2, 4, 6, 8, 10
N_ACT = 12


# ---------------------------------------------------------------- rigid body
@_kernel
def mass(P: np.ndarray, c2: float) -> tuple[float, float, float]:
    """(m11, m12, m22) of M(q): rigid links, rotors on the diagonal, added mass."""
    return P[M11_0] + (P[M11_1] + P[M11_2] * c2) * c2, P[M12_0] + P[M12_1] * c2, P[M22]


@_kernel
def rigid_cdq(P: np.ndarray, s2: float, dq1: float, dq2: float) -> tuple[float, float]:
    """C(q, q') q' of the rigid links (rotor and added-mass parts are constant or in hydro)."""
    h = P[P3] * s2
    return -h * (2.0 * dq1 + dq2) * dq2, h * dq1 * dq1


@_kernel
def gravity(P: np.ndarray, s1: float, c1: float, s12: float, c12: float) -> tuple[float, float]:
    """G = dV/dq, V = -(k1 g.e1 + k2 g.e12) with g the unit gravity direction (weight - buoyancy)."""
    g2 = P[K2] * (P[GX] * s12 - P[GY] * c12)
    return P[K1] * (P[GX] * s1 - P[GY] * c1) + g2, g2


@_kernel
def potential(P: np.ndarray, s1: float, c1: float, s12: float, c12: float) -> float:
    return -(P[K1] * (P[GX] * c1 + P[GY] * s1) + P[K2] * (P[GX] * c12 + P[GY] * s12))


# ---------------------------------------------------------------- water
@_kernel
def waves(P: np.ndarray, px: float, py: float, t: float) -> tuple[float, float, float, float, float, float]:
    """Airy-wave particle velocity and local acceleration at base-frame point (px, py).

    Returns (vx, vy, ax, ay, v_out, wet): in-plane components in the base frame, the
    out-of-plane velocity (waves heading off the arm's plane) and 1.0 if the point is below the
    instantaneous free surface (0.0 and no flow above it). With eta = A cos(theta),
    theta = k X cos(heading) - omega t + phase, X the horizontal in-plane coordinate from joint 1
    and z the elevation above still water:
        u = A omega cosh(k(z+d))/sinh(kd) cos(theta),  w = A omega sinh(k(z+d))/sinh(kd) sin(theta)
        du/dt = A omega^2 cosh(..)/sinh(kd) sin(theta),  dw/dt = -A omega^2 sinh(..)/sinh(kd) cos(theta)
    Wheeler stretching evaluates them at z_s = d (z - eta)/(d + eta), so the surface gets the
    still-water-level kinematics; without it (linear theory) points above z = 0 get no flow.
    """
    x = P[HX] * px + P[HY] * py
    z = P[UPX] * px + P[UPY] * py - P[JOINT1_DEPTH]
    theta = P[KX] * x - P[OMEGA] * t + P[PHASE]
    ct = math.cos(theta)
    st = math.sin(theta)
    amp = P[AMP]
    d = P[DEPTH]
    eta = amp * ct
    if P[WHEELER] != 0.0:
        if z > eta:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        z = d * (z - eta) / (d + eta)
    elif z > 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    e = math.exp(P[WAVENUM] * (z + d))
    ch = 0.5 * (e + 1.0 / e) * P[INV_SINH_KD]
    sh = 0.5 * (e - 1.0 / e) * P[INV_SINH_KD]
    aw = amp * P[OMEGA]
    aw2 = aw * P[OMEGA]
    uh = aw * ch * ct            # along the propagation direction
    w = aw * sh * st             # vertical
    ah = aw2 * ch * st
    az = -aw2 * sh * ct
    ui = uh * P[COS_HEADING]     # in the arm's plane
    ai = ah * P[COS_HEADING]
    return (ui * P[HX] + w * P[UPX], ui * P[HY] + w * P[UPY],
            ai * P[HX] + az * P[UPX], ai * P[HY] + az * P[UPY], uh * P[SIN_HEADING], 1.0)


@_kernel
def hydro(P: np.ndarray, R: np.ndarray, KD: np.ndarray, KI: np.ndarray,
          s1: float, c1: float, s2: float, c2: float, s12: float, c12: float,
          dq1: float, dq2: float, cx: float, cy: float, t: float) -> tuple[float, float]:
    """Hydrodynamic generalized force on the left of Eq. 1 (D(q, q') q' of the paper, time-varying
    with waves): added-mass velocity product minus the strips' driving forces.

    Strip j of link i (at r = R[i, j], normal n_i = (-sin, cos) of the link's absolute angle)
    feels, per its Gauss-Legendre weight folded into KD and KI, the normal force
        f = KD |v_perp| v_rel + KI a_n,   v_rel = n . (u_water - p'),   a_n = n . du_water/dt,
    KD = 0.5 rho Cd D dr (Morison drag) and KI = rho (pi D^2/4) (1 + Ca) dr (Froude-Krylov plus
    the added mass of the flow's acceleration; the body's own added mass is in M). v_perp also
    holds the out-of-plane flow, which loads the cylinder but gives no joint torque.
    """
    a1 = P[A1]
    jdq = -a1 * s2 * dq1 * dq2  # J_n' q' on link 2: the added-mass velocity product (see model.py)
    h1 = (a1 * c2 * P[AM0] + P[AM1]) * jdq
    h2 = P[AM1] * jdq
    with_waves = P[WAVES] != 0.0
    if P[DRAG] == 0.0 and not with_waves:
        return h1, h2
    q1g = 0.0
    q2g = 0.0
    n = R.shape[1]
    for j in range(n):  # link 1: p = r e1, normal body velocity r q1'
        r = R[0, j]
        wx, wy, ax, ay, vo, wet = cx, cy, 0.0, 0.0, 0.0, 1.0
        if with_waves:
            ux, uy, ax, ay, vo, wet = waves(P, r * c1, r * s1, t)
            wx += ux
            wy += uy
        if wet != 0.0:
            v = -s1 * wx + c1 * wy - r * dq1
            speed = math.sqrt(v * v + vo * vo) if vo != 0.0 else abs(v)
            q1g += r * (KD[0, j] * speed * v + KI[0, j] * (-s1 * ax + c1 * ay))
    for j in range(n):  # link 2: p = a1 e1 + r e12, normal body velocity a1 cos(q2) q1' + r (q1' + q2')
        r = R[1, j]
        wx, wy, ax, ay, vo, wet = cx, cy, 0.0, 0.0, 0.0, 1.0
        if with_waves:
            ux, uy, ax, ay, vo, wet = waves(P, a1 * c1 + r * c12, a1 * s1 + r * s12, t)
            wx += ux
            wy += uy
        if wet != 0.0:
            v = -s12 * wx + c12 * wy - (a1 * c2 * dq1 + r * (dq1 + dq2))
            speed = math.sqrt(v * v + vo * vo) if vo != 0.0 else abs(v)
            f = KD[1, j] * speed * v + KI[1, j] * (-s12 * ax + c12 * ay)
            q1g += (a1 * c2 + r) * f
            q2g += r * f
    return h1 - q1g, h2 - q2g


@_kernel
def accel(P: np.ndarray, R: np.ndarray, KD: np.ndarray, KI: np.ndarray, q1: float, q2: float,
          dq1: float, dq2: float, tau1: float, tau2: float, t: float) -> tuple[float, float]:
    """q'' from M q'' = tau - C q' - D q' - G, tau the total joint torque (drive + w - friction)."""
    s1 = math.sin(q1)
    c1 = math.cos(q1)
    s2 = math.sin(q2)
    c2 = math.cos(q2)
    s12 = math.sin(q1 + q2)
    c12 = math.cos(q1 + q2)
    m11, m12, m22 = mass(P, c2)
    cq1, cq2 = rigid_cdq(P, s2, dq1, dq2)
    g1, g2 = gravity(P, s1, c1, s12, c12)
    h1, h2 = hydro(P, R, KD, KI, s1, c1, s2, c2, s12, c12, dq1, dq2, P[CX], P[CY], t)
    r1 = tau1 - cq1 - h1 - g1
    r2 = tau2 - cq2 - h2 - g2
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


# ---------------------------------------------------------------- actuators
@_kernel
def motor_torque(ACT: np.ndarray, j: int, cmd: float, w: float) -> float:
    """The drive's output torque for command ``cmd`` at joint speed w: saturated at the maximum
    torque; torque in the direction of motion derated linearly to zero over the last BAND rad/s
    below WMAX (the speed limit); braking torque is never derated."""
    lim = ACT[LIM + j]
    tau = min(max(cmd, -lim), lim)
    if tau * w > 0.0:
        cap = lim * min(max((ACT[WMAX + j] - abs(w)) / ACT[BAND + j], 0.0), 1.0)
        if abs(tau) > cap:
            tau = math.copysign(cap, tau)
    return tau


@_kernel
def coulomb_viscous(fc: float, b: float, ws: float, w: float) -> float:
    """The one friction law: smooth Coulomb ``Fc tanh(w / w_s)`` plus viscous ``b w`` at speed w.

    The sim's gear friction (``friction``) and the controllers' nominal-friction feedforward
    (``uwarm_core.friction.NominalFriction``) both evaluate it, each with its own parameters."""
    return fc * math.tanh(w / ws) + b * w


@_kernel
def friction(ACT: np.ndarray, j: int, w: float) -> float:
    """Gear friction opposing motion: smooth Coulomb Fc tanh(w / w_s) plus viscous b w."""
    return coulomb_viscous(ACT[COULOMB + j], ACT[VISCOUS + j], ACT[VSCALE + j], w)


@_kernel
def stage(P: np.ndarray, R: np.ndarray, KD: np.ndarray, KI: np.ndarray, ACT: np.ndarray,
          q1: float, q2: float, dq1: float, dq2: float, cmd1: float, cmd2: float,
          w1: float, w2: float, t: float) -> tuple[float, float]:
    """q'' of the arm with its actuators: drive torque + external w - friction."""
    tau1 = motor_torque(ACT, 0, cmd1, dq1) + w1 - friction(ACT, 0, dq1)
    tau2 = motor_torque(ACT, 1, cmd2, dq2) + w2 - friction(ACT, 1, dq2)
    return accel(P, R, KD, KI, q1, q2, dq1, dq2, tau1, tau2, t)


@_kernel
def stage_times(t0: float, dt: float, steps0: int, n: int, out: np.ndarray) -> None:
    """The stage times of n RK4 steps from step ``steps0``, as ``rk4`` computes them: out[2 i] is step
    i's start, out[2 i + 1] its midpoint, out[2 n] the end (2 n + 1 entries)."""
    half = 0.5 * dt
    for i in range(n):
        t = t0 + (steps0 + i) * dt
        out[2 * i] = t
        out[2 * i + 1] = t + half
    out[2 * n] = t0 + (steps0 + n) * dt


@_kernel
def rk4(P: np.ndarray, R: np.ndarray, KD: np.ndarray, KI: np.ndarray, ACT: np.ndarray,
        x: np.ndarray, cmd1: float, cmd2: float, W: np.ndarray, w0: int,
        t0: float, dt: float, steps0: int, n: int, progress: np.ndarray) -> int:
    """n classic RK4 steps of state x = (q1, q2, q1', q2') in place, command held.

    Step i runs from t0 + (steps0 + i) dt; W[w0 + 2 i + k] is the external torque at its stage
    time k dt/2 (k = 0, 1, 2). Returns the number of steps done: fewer than n if the next state
    would not be finite (x then holds the last finite one). progress[0] counts the steps done as
    they complete (for a caller whose pure-Python run raised half-way).
    """
    half = 0.5 * dt
    sixth = dt / 6.0
    q1, q2, v1, v2 = x[0], x[1], x[2], x[3]
    for i in range(n):
        t = t0 + (steps0 + i) * dt
        tm = t + half
        te = t0 + (steps0 + i + 1) * dt  # the same float as the next step's start
        k = w0 + 2 * i
        a1, b1 = stage(P, R, KD, KI, ACT, q1, q2, v1, v2, cmd1, cmd2, W[k, 0], W[k, 1], t)
        x1, x2, y1, y2 = q1 + half * v1, q2 + half * v2, v1 + half * a1, v2 + half * b1
        a2, b2 = stage(P, R, KD, KI, ACT, x1, x2, y1, y2, cmd1, cmd2, W[k + 1, 0], W[k + 1, 1], tm)
        z1, z2, u1, u2 = q1 + half * y1, q2 + half * y2, v1 + half * a2, v2 + half * b2
        a3, b3 = stage(P, R, KD, KI, ACT, z1, z2, u1, u2, cmd1, cmd2, W[k + 1, 0], W[k + 1, 1], tm)
        e1, e2, f1, f2 = q1 + dt * u1, q2 + dt * u2, v1 + dt * a3, v2 + dt * b3
        a4, b4 = stage(P, R, KD, KI, ACT, e1, e2, f1, f2, cmd1, cmd2, W[k + 2, 0], W[k + 2, 1], te)
        nq1 = q1 + sixth * (v1 + 2.0 * (y1 + u1) + f1)
        nq2 = q2 + sixth * (v2 + 2.0 * (y2 + u2) + f2)
        nv1 = v1 + sixth * (a1 + 2.0 * (a2 + a3) + a4)
        nv2 = v2 + sixth * (b1 + 2.0 * (b2 + b3) + b4)
        if not (math.isfinite(nq1) and math.isfinite(nq2) and math.isfinite(nv1) and math.isfinite(nv2)):
            return i
        q1, q2, v1, v2 = nq1, nq2, nv1, nv2
        x[0] = q1
        x[1] = q2
        x[2] = v1
        x[3] = v2
        progress[0] = i + 1
    return n


@_kernel
def rk4_batch(P: np.ndarray, R: np.ndarray, KD: np.ndarray, KI: np.ndarray, ACT: np.ndarray,
              X: np.ndarray, A: np.ndarray, C: np.ndarray, switch: np.ndarray, W: np.ndarray, alive: np.ndarray,
              t0: float, dt: float, steps0: int, n: int, done: np.ndarray, progress: np.ndarray) -> None:
    """``rk4`` for B plants over one period of n steps: plant b (row b of every array) holds command
    A[b] for its first switch[b] steps, then C[b] (a command delay that ends inside the period).

    W[b] (or W[0] when W holds one row: a disturbance every plant shares) is b's stage disturbance
    as ``rk4`` reads it. Plants with ``alive[b]`` false are skipped. done[b]: the steps b completed,
    fewer than n if its next state would not be finite (X[b] then holds the last finite one);
    progress[b]: those of the segment under way (``rk4``'s, for a pure-Python run that raised)."""
    for b in range(X.shape[0]):
        done[b] = 0
        if not alive[b]:
            continue
        w = W[b] if W.shape[0] > 1 else W[0]
        s = switch[b]
        prog = progress[b:b + 1]
        if s > 0:
            prog[0] = 0
            done[b] = rk4(P[b], R[b], KD[b], KI[b], ACT[b], X[b], A[b, 0], A[b, 1], w, 0, t0, dt, steps0, s, prog)
        if done[b] == s and s < n:
            prog[0] = 0
            done[b] += rk4(P[b], R[b], KD[b], KI[b], ACT[b], X[b], C[b, 0], C[b, 1], w, 2 * s, t0, dt, steps0 + s,
                           n - s, prog)


@_kernel
def applied_batch(ACT: np.ndarray, active: np.ndarray, X: np.ndarray, out: np.ndarray) -> None:
    """``motor_torque`` of every plant's active command at its current speed: out[b, j]."""
    for b in range(X.shape[0]):
        for j in range(2):
            out[b, j] = motor_torque(ACT[b], j, active[b, j], X[b, 2 + j])


# ---------------------------------------------------------------- the paper's observer
@_kernel
def fal_eso(z1: np.ndarray, z2: np.ndarray, z3: np.ndarray, q: np.ndarray, U: np.ndarray, coef: np.ndarray,
            p1: float, p2: float, p3: float, h: float, substeps: int) -> None:
    """Eq. 11's observer (uwarm_control.eso.Eso.step, which documents it) over one period, in place, for
    every entry of the flat arrays z1, z2, z3 (q, U held): entry i is joint i % n, coef[j] =
    (h b1, h^2 b2, h^3 b3, h b2, h b3, delta) of joint j. Here, not in the controller, so that a
    study's many observers run compiled; on floats, so that compiled and Python agree to the bit
    (numba's ``**`` is libm's pow, as Python's is)."""
    n = coef.shape[0]
    for i in range(z1.size):
        j = i % n
        hb1, h2b2, h3b3 = float(coef[j, 0]), float(coef[j, 1]), float(coef[j, 2])
        hb2, hb3, d = float(coef[j, 3]), float(coef[j, 4]), float(coef[j, 5])
        qi = float(q[i])
        e, a, b = float(z1[i]) - qi, float(z2[i]), float(z3[i])
        hU = h * float(U[i])
        for _ in range(substeps):
            m = abs(e)
            if m < d:
                m = d  # inside fal's linear segment the secant gain is d^(alpha-1)
            k2 = m ** p2
            k3 = m ** p3
            rhs2 = a + hU
            e = (e + h * rhs2 + h * h * b) / (1.0 + hb1 * m ** p1 + h2b2 * k2 + h3b3 * k3)
            b = b - hb3 * k3 * e
            a = rhs2 + h * b - hb2 * k2 * e
        z1[i], z2[i], z3[i] = qi + e, a, b
