"""Servo physics with no I/O: a geared DC motor, its load, heat, and a motion profile.

Everything is at the servo's output shaft (after the gearbox) in SI units: angle in
rad, speed in rad/s, torque in N m, current in A, voltage in V, time in s. The crank
sits behind a further transmission of ``ratio`` output revolutions per crank revolution;
what it does is the plant's (``plant.py``). Load callables of crank phase and speed are
built here from a torque table.

The electrical time constant (L/R, tens of µs) is neglected: I = (V - Ke w) / R.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mechhw.drivers.sim.plant import LoadTorque

TWO_PI = 2.0 * math.pi


@dataclasses.dataclass
class DCMotor:
    """Geared permanent-magnet DC motor seen at the output shaft.

    Built from datasheet stall/no-load points: ``Kt = stall torque / stall current``
    (N m/A), ``R = rated V / stall current`` (ohm), ``Ke = rated V / no-load speed``
    (V s/rad). Then stall torque at V is ``Kt V / R`` and no-load speed ``V / Ke``.
    ``J`` is the rotor inertia reflected through the gearbox (kg m^2).
    """

    Kt: float
    Ke: float
    R: float
    J: float

    @classmethod
    def from_spec(cls, spec) -> "DCMotor":
        w0 = spec.no_load_rpm * TWO_PI / 60.0
        return cls(
            Kt=spec.stall_torque_Nm / spec.stall_current_A,
            Ke=spec.rated_voltage_V / w0,
            R=spec.rated_voltage_V / spec.stall_current_A,
            J=spec.rotor_inertia * spec.gear_ratio**2,
        )

    @property
    def gear_efficiency(self) -> float:
        """Kt / Ke: the datasheet's stall and no-load points disagree by the gearbox loss.

        An ideal motor has Kt = Ke (SI); the output torque per amp is lower by the
        gearbox efficiency, so power in = I^2 R + tau w / efficiency.
        """
        return self.Kt / self.Ke

    def current(self, V: float, w: float) -> float:
        """Winding current (A) at terminal voltage V and shaft speed w (rad/s)."""
        return (V - self.Ke * w) / self.R

    def torque(self, V: float, w: float) -> float:
        """Electromagnetic torque at the output shaft (N m)."""
        return self.Kt * self.current(V, w)

    def no_load_speed(self, V: float) -> float:
        return V / self.Ke

    def stall_torque(self, V: float) -> float:
        return self.Kt * V / self.R


@dataclasses.dataclass
class Friction:
    """Coulomb + viscous friction at the output shaft: ``Tc sign(w) + b w`` (N m, N m s/rad)."""

    coulomb_Nm: float = 0.0
    viscous_Nms: float = 0.0


@dataclasses.dataclass
class Thermal:
    """First-order winding temperature: ``C dT/dt = I^2 R - (T - T_amb) / R_th`` (°C, W)."""

    ambient_C: float = 25.0
    R_th: float = 6.0  # K/W
    C_th: float = 50.0  # J/K  (time constant 300 s)
    T: float = 25.0

    def step(self, dt: float, power_W: float) -> None:
        self.T += dt * (power_W - (self.T - self.ambient_C) / self.R_th) / self.C_th


@dataclasses.dataclass
class OverloadMonitor:
    """Leaky timer of |torque| above ``limit_Nm``: trips after ``time_s`` sustained."""

    limit_Nm: float
    time_s: float = 1.5
    acc: float = 0.0

    def step(self, dt: float, torque_Nm: float) -> bool:
        if abs(torque_Nm) > self.limit_Nm:
            self.acc += dt
        else:
            self.acc = max(0.0, self.acc - dt)
        return self.acc >= self.time_s


class Profile:
    """Velocity-based trapezoidal profile (X-series style) in rad and rad/s.

    ``vmax`` <= 0 means unlimited (step); ``amax`` <= 0 means no ramp (rectangular).
    ``track_velocity`` ramps the reference speed toward a goal speed (velocity mode);
    ``track_position`` moves the reference position toward a goal position.
    ``kind`` is the Moving Status profile type: 0 step, 1 rectangular, 2 triangular,
    3 trapezoidal.
    """

    def __init__(self):
        self.p = 0.0
        self.v = 0.0
        self.kind = 0
        self.active = False

    def reset(self, p: float, v: float = 0.0) -> None:
        self.p, self.v, self.active = p, v, False

    def track_velocity(self, goal_w: float, amax: float, dt: float) -> None:
        if amax <= 0:
            self.v = goal_w
        else:
            dv = goal_w - self.v
            self.v += max(-amax * dt, min(amax * dt, dv))
        self.active = self.v != goal_w
        self.kind = 0 if amax <= 0 else 3
        self.p += self.v * dt

    def track_position(self, goal: float, vmax: float, amax: float, dt: float) -> None:
        err = goal - self.p
        if vmax <= 0:
            self.p, self.v, self.active, self.kind = goal, 0.0, False, 0
            return
        if abs(err) < 1e-12 and abs(self.v) < 1e-9:
            self.p, self.v, self.active = goal, 0.0, False
            return
        s = math.copysign(1.0, err) if err else -math.copysign(1.0, self.v)
        if amax <= 0:
            v = s * min(vmax, abs(err) / dt)
            self.kind = 1
        else:
            # speed that still allows stopping at the goal: v^2 = 2 a d
            v_stop = math.sqrt(2.0 * amax * abs(err))
            v_target = s * min(vmax, v_stop)
            dv = v_target - self.v
            v = self.v + max(-amax * dt, min(amax * dt, dv))
            self.kind = 3 if v_stop >= vmax else 2
        step = v * dt
        if abs(step) >= abs(err) and (err == 0 or step * err > 0):
            self.p, self.v, self.active = goal, 0.0, False
            return
        self.p += step
        self.v = v
        self.active = True


def _periodic(ph: np.ndarray, values: np.ndarray):
    order = np.argsort(ph % 1.0)
    ph, v = ph[order] % 1.0, values[order]
    return np.concatenate([ph[-1:] - 1.0, ph, ph[:1] + 1.0]), np.concatenate([v[-1:], v, v[:1]])


def load_from_table(phase, torque_Nm, speed_coeff=None) -> LoadTorque:
    """Periodic load from samples over one cycle: phase (n,) revs in [0, 1), torque (n,) N m.

    Linear interpolation, wrapping at phase 1. Without ``speed_coeff`` the speed argument
    is ignored (a torque.csv is quasi-static at one speed). With ``speed_coeff`` (n,)
    N m s^2/rad^2 the load is ``torque + speed_coeff * w^2``, w = 2 pi speed: the
    constant-speed torque of a one-degree-of-freedom mechanism, G(phi) + 1/2 M'(phi) w^2.
    """
    ph = np.asarray(phase, dtype=float)
    tq = np.asarray(torque_Nm, dtype=float)
    q = None if speed_coeff is None else np.asarray(speed_coeff, dtype=float)
    if ph.ndim != 1 or ph.shape != tq.shape or ph.size < 2 or (q is not None and q.shape != ph.shape):
        raise ValueError("load table needs matching 1-D phase and torque columns with >= 2 rows")
    if not (np.all(np.isfinite(ph)) and np.all(np.isfinite(tq)) and (q is None or np.all(np.isfinite(q)))):
        raise ValueError("load table has non-finite values")
    xp, fp = _periodic(ph, tq)
    if q is None:
        def load_torque(phase_rev: float, speed_rps: float) -> float:
            return float(np.interp(phase_rev % 1.0, xp, fp))
    else:
        _, fq = _periodic(ph, q)

        def load_torque(phase_rev: float, speed_rps: float) -> float:
            x = phase_rev % 1.0
            return float(np.interp(x, xp, fp) + np.interp(x, xp, fq) * (TWO_PI * speed_rps) ** 2)

    return load_torque


def constant_load(torque_Nm: float) -> LoadTorque:
    """A load that needs the same torque at every phase (N m at the crank)."""

    def load_torque(phase_rev: float, speed_rps: float) -> float:
        return torque_Nm

    return load_torque
