"""Mass properties and the torque the input driver must supply over a cycle.

Not in the paper: the bench tests compare motors against it. At a constant input speed
the driver's power equals the rate of change of the assembly's energy (no friction):

    P = sum_i m_i (a_i - g) . v_i + omega_i^T I_i omega_dot_i,   tau = P / omega_driver

(the virtual-work statement through the same kinematics). Velocities and accelerations
come from states solved at t - h, t, t + h on the same branch (``solver.solve_at``),
so the kinematics of any assembly the solver handles is differentiated exactly to
O(h^2). Units: positions mm, masses kg, inertia kg mm^2, torque N m.
"""

from __future__ import annotations

import numpy as np

from mechhw.design import sweep
from mechhw.design.sensitivity import phase_tangent
from mechhw.design.solver import Trajectory, solve_at


def _com_and_rotation(model, states):
    """World centres of mass (T, N, 3) mm and rotations (T, N, 3, 3) of states (T, N, 6)."""
    R = sweep.rotations(states)
    return sweep.centres_of_mass(model, states[None], R[None])[0], R


def _three_point_states(traj: Trajectory, h: float):
    """Plain states at t, t + h, t - h, all solved to a tight tolerance on one branch."""
    model, t = traj.model, traj.phases
    Sf, chart, v = phase_tangent(traj)
    return (solve_at(model, Sf, t, chart), solve_at(model, Sf + h * v, t + h, chart),
            solve_at(model, Sf - h * v, t - h, chart))


def _rates(traj: Trajectory, rpm: float, h: float):
    """Per body at constant ``rpm``: com velocity and acceleration (T, N, 3) m/s, m/s^2,
    and body-frame angular velocity and acceleration (T, N, 3) rad/s, rad/s^2."""
    if rpm <= 0:
        raise ValueError("rpm must be > 0")
    S, Sp, Sm = _three_point_states(traj, h)
    f = rpm / 60.0  # input revolutions per second
    (c0, R0), (cp, Rp), (cm, Rm) = (_com_and_rotation(traj.model, x) for x in (S, Sp, Sm))
    vel = (cp - cm) / (2 * h) * f * 1e-3
    acc = (cp - 2 * c0 + cm) / (h * h) * f * f * 1e-3
    Rd = (Rp - Rm) / (2 * h) * f
    Rdd = (Rp - 2 * R0 + Rm) / (h * h) * f * f
    RT = np.swapaxes(R0, -1, -2)
    W = Rd @ RT  # [omega]x in the world frame
    Wd = Rdd @ RT + Rd @ np.swapaxes(Rd, -1, -2)  # its time derivative
    om = _vee(0.5 * (W - np.swapaxes(W, -1, -2)))
    omd = _vee(0.5 * (Wd - np.swapaxes(Wd, -1, -2)))
    # body frame: omega_b = R^T omega and d/dt omega_b = R^T omega_dot (R^T-dot omega = 0)
    return c0, vel, acc, np.einsum("tnji,tnj->tni", R0, om), np.einsum("tnji,tnj->tni", R0, omd)


def _vee(W):
    return np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)


def driver_torque(traj: Trajectory, rpm: float, h: float = 1e-4) -> np.ndarray:
    """Torque (T,) N m the input driver applies at constant ``rpm``, positive along its rotation."""
    p = traj.model.params
    _, vel, acc, ob, obd = _rates(traj, rpm, h)
    power = np.einsum("n,tnk,tnk->t", p.mass[0], acc - p.gravity[0], vel)
    power = power + np.einsum("nk,tnk,tnk->t", p.inertia[0] * 1e-6, ob, obd)
    omega_drv = abs(p.drv_ratio[0, 0]) * 2 * np.pi * rpm / 60.0
    return power / omega_drv


def energy(traj: Trajectory, rpm: float, h: float = 1e-4) -> np.ndarray:
    """Kinetic (translation + rotation) + gravitational potential energy (T,) J at ``rpm``."""
    p = traj.model.params
    c0, vel, _, ob, _ = _rates(traj, rpm, h)
    ke = 0.5 * np.einsum("n,tnk,tnk->t", p.mass[0], vel, vel)
    ke = ke + 0.5 * np.einsum("nk,tnk,tnk->t", p.inertia[0] * 1e-6, ob, ob)
    pe = -np.einsum("n,tnk,k->t", p.mass[0], c0 * 1e-3, p.gravity[0])
    return ke + pe


def generalized(traj: Trajectory, h: float = 1e-4):
    """The assembly as one degree of freedom q, the driver's angle along its rotation (rad).

    Returns ``(M, dM, G)`` (T,) each: generalized inertia kg m^2, its derivative dM/dq, and
    the gravity torque N m, so that the driver torque along any motion q(t) is

        tau = M(q) q_ddot + 1/2 M'(q) q_dot^2 + G(q)

    (Lagrange for a one-DOF system; at constant speed this is ``driver_torque``).
    """
    p = traj.model.params
    rpm = 60.0  # any speed: the rates are scaled back to unit speed
    _, vel, acc, ob, obd = _rates(traj, rpm, h)
    w = abs(p.drv_ratio[0, 0]) * 2 * np.pi * rpm / 60.0  # dq/dt
    m, inertia = p.mass[0], p.inertia[0] * 1e-6
    M = (np.einsum("n,tnk,tnk->t", m, vel, vel) + np.einsum("nk,tnk,tnk->t", inertia, ob, ob)) / w**2
    inertial_power = np.einsum("n,tnk,tnk->t", m, acc, vel) + np.einsum("nk,tnk,tnk->t", inertia, ob, obd)
    dM = 2 * inertial_power / w**3
    G = -np.einsum("n,tnk,k->t", m, vel, p.gravity[0]) / w
    return M, dM, G
