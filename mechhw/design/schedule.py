"""Crank phase schedules derived from the simulation, for a motor turning the input crank.

A Schedule is a timed sequence of crank phases (revolutions, from 0) that a CrankDriver
streams. Three kinds:

* ``constant``: constant rpm with acceleration-limited start and stop (trapezoid);
* ``timing``: plays a non-circular gear pair's phase profile f on the motor: the input
  turns at constant speed and the crank follows f, to preview the timing before the
  gears are printed (paper Sec. 4.3);
* ``torque_limited``: the fastest schedule whose predicted torque stays inside the motor's
  torque-speed line (not in the paper): time-optimal parameterization of the 1-DOF motion
  tau = M(q) q'' + 1/2 M'(q) q'^2 + G(q) (``dynamics.generalized``) by the phase-plane
  method: forward pass at maximum acceleration, backward pass at maximum deceleration.

The crank is the design's input driver; crank phase c relates to the input phase t of the
simulation by c = |ratio| t.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from mechhw.design.dynamics import generalized
from mechhw.design.solver import Trajectory
from mechhw.design.gears.noncircular import PhaseProfile
from mechhw.errors import MechhwError

TWO_PI = 2.0 * np.pi


@dataclasses.dataclass
class Schedule:
    """Crank phase over time. time_s, phase (crank rev), velocity_rps, torque_Nm: (n,)."""

    kind: str
    time_s: np.ndarray
    phase: np.ndarray
    velocity_rps: np.ndarray
    torque_Nm: np.ndarray | None = None  # predicted at the crank, if a design was given

    @property
    def duration(self) -> float:
        return float(self.time_s[-1])

    def csv(self) -> str:
        cols = ["time_s", "phase", "velocity_rps"] + (["torque_Nm"] if self.torque_Nm is not None else [])
        data = [self.time_s, self.phase, self.velocity_rps] + ([self.torque_Nm] if self.torque_Nm is not None else [])
        lines = [",".join(cols)] + [",".join(f"{v:.9g}" for v in r) for r in np.column_stack(data)]
        return "\n".join(lines) + "\n"


@dataclasses.dataclass(frozen=True)
class MotorLimits:
    """A motor at the crank: torque-speed line tau_max(w) = stall * (1 - w / no_load), its
    own inertia and friction (both reflected to the crank), and the device's caps."""

    stall_torque_Nm: float
    no_load_rps: float
    max_rps: float | None = None  # an extra speed cap (e.g. the config's max_rpm / 60)
    inertia_kgm2: float = 0.0  # rotor and gearbox, reflected to the crank
    friction_Nm: float = 0.0  # Coulomb friction of the drive, at the crank
    max_accel_rps2: float | None = None  # the device's acceleration limit

    def torque_at(self, rps) -> np.ndarray:
        return self.stall_torque_Nm * np.clip(1.0 - np.abs(rps) / self.no_load_rps, 0.0, None)


class Dynamics1D:
    """M(q), M'(q), G(q) of a simulated design, interpolated at any crank phase."""

    def __init__(self, traj: Trajectory):
        self.M, self.dM, self.G = generalized(traj)
        self.t = traj.phases
        self.ratio = abs(float(traj.model.params.drv_ratio[0, 0]))
        if not np.allclose(np.diff(self.t), 1.0 / len(self.t)) or abs(self.t[0]) > 1e-12:
            raise ValueError("dynamics need a trajectory sampled uniformly over one cycle from phase 0")

    def at(self, crank_phase):
        u = np.asarray(crank_phase, float) / self.ratio
        f = lambda y: np.interp(u, self.t, y, period=1.0)  # noqa: E731
        return f(self.M), f(self.dM), f(self.G)

    def torque(self, crank_phase, velocity_rps, accel_rps2) -> np.ndarray:
        """Predicted torque N m at the crank along a motion (arrays of equal shape)."""
        M, dM, G = self.at(crank_phase)
        w, a = TWO_PI * np.asarray(velocity_rps), TWO_PI * np.asarray(accel_rps2)
        return M * a + 0.5 * dM * w * w + G


def _resample(kind, t, c, dt, dyn: Dynamics1D | None, v_nodes=None) -> Schedule:
    """Uniform time samples of c(t); with node velocities, a C1 Hermite interpolant (so a
    coarse phase grid does not turn into steps of velocity)."""
    n = max(2, int(np.ceil(t[-1] / dt)) + 1)
    tt = np.linspace(0.0, t[-1], n)
    if v_nodes is None:
        cc = np.interp(tt, t, c)
        v = np.gradient(cc, tt)
    else:
        h = CubicHermiteSpline(t, c, v_nodes)
        cc, v = h(tt), h(tt, 1)
    a = np.gradient(v, tt)
    tau = dyn.torque(cc, v, a) if dyn is not None else None
    return Schedule(kind, tt, cc, v, tau)


def constant(rpm: float, cycles: float = 1.0, accel_rps2: float = 2.0, dt: float = 0.005,
             traj: Trajectory | None = None) -> Schedule:
    """Constant crank speed with trapezoidal start and stop, ending at ``cycles`` revolutions."""
    if rpm <= 0 or cycles <= 0 or accel_rps2 <= 0:
        raise ValueError("rpm, cycles and accel must be > 0")
    v = rpm / 60.0
    t_ramp = v / accel_rps2
    c_ramp = 0.5 * accel_rps2 * t_ramp**2
    if 2 * c_ramp > cycles:  # triangle: never reaches full speed
        t_ramp = np.sqrt(cycles / accel_rps2)
        v, c_ramp = accel_rps2 * t_ramp, cycles / 2
    t_cruise = (cycles - 2 * c_ramp) / v
    T = 2 * t_ramp + t_cruise
    t = np.linspace(0.0, T, max(3, int(np.ceil(T / dt)) + 1))
    c = np.where(t < t_ramp, 0.5 * accel_rps2 * t**2,
                 np.where(t < t_ramp + t_cruise, c_ramp + v * (t - t_ramp),
                          cycles - 0.5 * accel_rps2 * np.clip(T - t, 0, None) ** 2))
    return _resample("constant", t, c, dt, Dynamics1D(traj) if traj is not None else None)


def timing(profile: PhaseProfile, rpm: float, cycles: float = 1.0, accel_rps2: float = 2.0, dt: float = 0.005,
           traj: Trajectory | None = None) -> Schedule:
    """The crank follows f(u) while the input u turns at constant rpm (ramped)."""
    base = constant(rpm, cycles, accel_rps2, dt)
    c = profile(base.phase)
    return _resample("timing", base.time_s, c, dt, Dynamics1D(traj) if traj is not None else None)


class MotorTooWeak(MechhwError, ValueError):
    """No schedule exists: the motor cannot turn the design past some phase (exit 3)."""

    exit_code = 3

    def __init__(self, phase: float, need: float, have: float):
        self.phase, self.need, self.have = phase, need, have
        super().__init__(f"the motor cannot turn the crank past phase {phase:.3f} rev: it needs "
                         f"{need:.3g} N m there, the motor gives {have:.3g} N m at stall (with margin)")


def torque_limited(traj: Trajectory, limits: MotorLimits, cycles: float = 1.0, margin: float = 0.8,
                   dt: float = 0.005, points_per_rev: int = 720, headroom: float = 0.9) -> Schedule:
    """Fastest schedule from rest to rest over ``cycles`` whose predicted torque (design +
    the motor's own inertia and friction) stays within ``margin`` times the motor's
    torque-speed line, at most ``headroom`` of the speed caps (the rest is left for the
    driver's phase correction) and within the device's acceleration limit. Raises
    MotorTooWeak if the motor cannot turn the design at all."""
    dyn = Dynamics1D(traj)
    n = int(np.ceil(cycles * points_per_rev))
    c = np.linspace(0.0, cycles, n + 1)
    q = TWO_PI * c
    dq = q[1] - q[0]
    M, dM, G = dyn.at(c)
    M = M + limits.inertia_kgm2
    w_nl = TWO_PI * limits.no_load_rps
    cap = (w_nl * headroom) ** 2
    if limits.max_rps is not None:
        cap = min(cap, (TWO_PI * limits.max_rps * headroom) ** 2)
    stall = margin * limits.stall_torque_Nm
    amax = np.inf if limits.max_accel_rps2 is None else TWO_PI * limits.max_accel_rps2
    fric = limits.friction_Nm

    def tmax(x):
        return stall * np.clip(1.0 - np.sqrt(np.maximum(x, 0.0)) / w_nl, 0.0, None)

    def xdot(k, x, sign):  # d(q'^2)/dq = 2 q'' at the bound of the torque and of q''
        # friction opposes the motion (q' > 0): it costs torque when speeding up, helps braking
        acc = (sign * tmax(x) - fric - 0.5 * dM[k] * x - G[k]) / M[k]
        return 2.0 * np.clip(acc, -amax, amax)

    if np.any(M <= 0):
        raise ValueError("the design has no inertia: give its components masses to plan a torque-limited run")
    def step(k, xk, sign):
        """q'^2 one grid step on at the torque bound (midpoint rule), never below the
        speed where the bound balances the load (found by bisection when it overshoots)."""
        e = xk + sign * dq * xdot(k, xk, sign)
        mid = min(cap, max(0.5 * (xk + max(e, 0.0)), 0.0))
        nxt = xk + sign * dq * xdot(k, mid, sign)
        if nxt <= 0.0 and sign * xdot(k, 0.0, sign) > 0:
            lo, hi = 0.0, max(mid, xk)
            for _ in range(60):
                m_ = 0.5 * (lo + hi)
                lo, hi = (m_, hi) if sign * xdot(k, m_, sign) > 0 else (lo, m_)
            nxt = lo
        return nxt

    x = np.empty(n + 1)
    x[0] = 0.0
    for k in range(n):  # forward: maximum acceleration, clipped to the speed cap
        nxt = step(k, x[k], +1.0)
        if nxt <= 0.0:
            raise MotorTooWeak(float(c[k] % 1.0), float(abs(G[k])), stall)
        x[k + 1] = min(cap, nxt)
    x[-1] = 0.0
    for k in range(n - 1, -1, -1):  # backward: maximum deceleration into every later state
        x[k] = min(x[k], max(step(k + 1, x[k + 1], -1.0), 0.0))
    interior = x[1:-1]
    if np.any(interior <= 0):
        k = 1 + int(np.argmax(interior <= 0))
        raise MotorTooWeak(float(c[k] % 1.0), float(abs(G[k])), stall)
    w = np.sqrt(x)
    t = np.concatenate([[0.0], np.cumsum(2 * dq / (w[1:] + w[:-1]))])
    return _resample("torque-limited", t, c, dt, dyn, w / TWO_PI)
