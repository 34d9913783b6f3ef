"""Sensitivities of the solved motion by the implicit function theorem (paper Eq. 4).

C(p, s_t(p)) = 0 for every phase t, so ds_t/dp = -(dC/ds)^+ dC/dp. dC/ds is analytic
(``constraints``); dC/dp comes from central differences of the constraints only, at the
same states, for assemblies rebuilt with perturbed parameters: no re-solve. The
pseudo-inverse is applied as a least-squares solve by reduced QR of the column-equilibrated
J (``solver.lstsq_step``), which handles the redundant rows of planar linkages in 3-D.

Phase sensitivities ds/dt use the same machinery with dC/dt = -2 pi ratio on the
driver rows.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from mechhw.design.assembly import Assembly
from mechhw.design.constraints import Planar, Spatial, dense, plain_states, rechart
from mechhw.design.model import Model, compile_assembly, stack_models
from mechhw.design.solver import TWO_PI, Trajectory, lstsq_step, marker_positions, prepare, solve
from mechhw.errors import AssemblyError


@dataclasses.dataclass
class Sensitivity:
    """Motion and its derivatives for one parameter vector p (P,)."""

    model: Model
    phases: np.ndarray  # (T,)
    states: np.ndarray  # (T, N, 6)
    markers: np.ndarray  # (T, M, 3) mm
    dstates_dp: np.ndarray  # (T, N, 6, P)
    dmarkers_dp: np.ndarray  # (T, M, 3, P) mm per unit of each parameter


def _steps(p: np.ndarray, rel: float) -> np.ndarray:
    return rel * np.maximum(1.0, np.abs(p))


def _pinv_apply(J: np.ndarray, R: np.ndarray) -> np.ndarray:
    """-J^+ R for batches: J (T, m, n), R (T, m, k) -> (T, n, k) (the paper's pseudo-inverse)."""
    out = lstsq_step(J, R)
    if out is None:
        raise AssemblyError("the Jacobian is singular at some phase (a dead point): no sensitivities there")
    return out


def state_jacobian(traj: Trajectory):
    """Form (planar or spatial), form states (T, N, d), dense dC/ds (T, m, n), driver
    angles (T, ndrv) and chart (None if planar) of a solved trajectory.

    Spatial trajectories carry the solver's gimbal-free charts, so dC/ds is well
    conditioned even where plain Euler angles are in gimbal lock.
    """
    model, phases = traj.model, traj.phases
    form = prepare(model).form
    p = model.params.take(np.zeros(len(phases), int))
    th = p.drv_offset + p.drv_ratio * TWO_PI * phases[:, None]
    S, base = _form_states(traj)
    _, vals = form.evaluate(p, S, th) if base is None else form.evaluate(p, S, th, base=base)
    return form, S, dense(form, vals), th, base


def _form_states(traj: Trajectory):
    if traj.model.planar:
        return Planar.from_spatial(traj.states), None
    if traj.form_states is not None and traj.chart is not None:
        return traj.form_states, traj.chart
    # plain states only (no gimbal lock assumed): chart them from the identity
    movable = traj.model.chartable()
    eye = np.broadcast_to(np.eye(3), traj.states.shape[:-1] + (3, 3)).copy()
    return rechart(traj.states, eye, movable)


def to_plain_tangent(model: Model, S: np.ndarray, base, dS: np.ndarray) -> np.ndarray:
    """Form-state tangents dS (T, N, d, K) -> plain-state tangents (T, N, 6, K)."""
    T, N, d, K = dS.shape
    if model.planar:
        full = np.zeros((T, N, 6, K))
        full[:, :, [0, 1, 5]] = dS
        return full
    eps = 1e-7
    out = np.empty((T, N, 6, K))
    for k in range(K):
        hi = plain_states(S + eps * dS[..., k], base)
        lo = plain_states(S - eps * dS[..., k], base)
        out[..., k] = (hi - lo) / (2 * eps)
    return out


def sensitivities(build: Callable[[np.ndarray], Assembly], p, phases, rel_step: float = 1e-6,
                  traj: Trajectory | None = None) -> Sensitivity:
    """ds/dp and dx_marker/dp at ``phases`` for the assembly ``build(p)``.

    ``traj`` may be passed when the motion at p is already solved at these phases.
    """
    p = np.asarray(p, float)
    P = len(p)
    phases = np.asarray(phases, float)
    T = len(phases)
    base = compile_assembly(build(p))
    if traj is None:
        traj = solve(base, phases).member(0)
    else:
        traj = dataclasses.replace(traj, model=base)
    states = traj.states
    h = _steps(p, rel_step)
    pert = []
    for k in range(P):
        for sgn in (1.0, -1.0):
            q = p.copy()
            q[k] += sgn * h[k]
            pert.append(compile_assembly(build(q)))
    stacked = stack_models([base] + pert)
    form, S, J, th, chart = state_jacobian(traj)
    # dC/dp at fixed states: evaluate all 2P perturbed parameter sets at all T states
    idx = np.repeat(np.arange(1, 2 * P + 1), T)
    pp = stacked.params.take(idx)
    Srep = np.tile(S, (2 * P,) + (1,) * (S.ndim - 1))
    threp = pp.drv_offset + pp.drv_ratio * TWO_PI * np.tile(phases, 2 * P)[:, None]
    C, _ = form.evaluate(pp, Srep, threp, jac=False) if chart is None else form.evaluate(
        pp, Srep, threp, jac=False, base=np.tile(chart, (2 * P, 1, 1, 1)))
    C = C.reshape(P, 2, T, -1)
    dCdp = ((C[:, 0] - C[:, 1]) / (2 * h[:, None, None])).transpose(1, 2, 0)  # (T, m, P)
    dS = _pinv_apply(J, dCdp)  # (T, n, P)
    N = base.n_comp
    d = form.dof
    dS_form = dS.reshape(T, N, d, P)
    dS = to_plain_tangent(base, S, chart, dS_form)
    # markers: x = T_c + R_c x(p): explicit part by differences, implicit part via dS
    mk = marker_positions(base, states[None])[0]
    dmk = np.zeros(mk.shape + (P,))
    if len(base.marker_point):
        mp = stacked.params.take(np.arange(1, 2 * P + 1))
        xs = marker_positions(base, np.broadcast_to(states, (2 * P,) + states.shape), mp)  # (2P, T, M, 3)
        xs = xs.reshape(P, 2, T, -1, 3)
        dmk = ((xs[:, 0] - xs[:, 1]) / (2 * h[:, None, None, None])).transpose(1, 2, 3, 0)
        dmk = dmk + marker_state_jacobian(base, S, chart) @ _marker_dS(base, dS_form)
    return Sensitivity(base, phases, states, mk, dS, dmk)


def _marker_dS(model: Model, dS: np.ndarray) -> np.ndarray:
    """Form-state tangents of each marker's component: (T, M, d, P)."""
    comp = model.point_comp[model.marker_point]
    return dS[:, comp]


def marker_state_jacobian(model: Model, S: np.ndarray, base=None) -> np.ndarray:
    """dx_marker / ds_component (T, M, 3, d) at form states S (T, N, d) (chart ``base``)."""
    comp = model.point_comp[model.marker_point]
    x = model.params.points[0, model.marker_point]  # (M, 3)
    T, M = S.shape[0], len(comp)
    if model.planar:
        a = S[:, comp, 2]
        c, s = np.cos(a), np.sin(a)
        out = np.zeros((T, M, 3, 3))
        out[:, :, 0, 0] = out[:, :, 1, 1] = 1.0
        out[:, :, 0, 2] = -s * x[:, 0] - c * x[:, 1]
        out[:, :, 1, 2] = c * x[:, 0] - s * x[:, 1]
        return out
    _, dR = Spatial.rotations(S[:, comp], None if base is None else base[:, comp])  # (T, M, 3, 3, 3)
    out = np.zeros((T, M, 3, 6))
    out[..., :3] = np.eye(3)
    out[..., 3:] = np.einsum("tmdij,mj->tmid", dR, x)
    return out


def phase_tangent(traj: Trajectory):
    """ds/dt per input revolution by the IFT, in the solver's coordinates.

    Returns (S, base, v): form states (T, N, d), their chart (None if planar) and
    ds/dt (T, N, d), ready for ``solver.solve_at`` predictions.
    """
    form, S, J, _, chart = state_jacobian(traj)
    T = len(traj.phases)
    dCdt = np.zeros((T, form.m, 1))
    dCdt[:, form.theta_rows(), 0] = -TWO_PI * traj.model.params.drv_ratio[0]
    v = _pinv_apply(J, dCdt).reshape(T, traj.model.n_comp, form.dof)
    return S, chart, v


def phase_velocity(traj: Trajectory) -> np.ndarray:
    """ds/dt (T, N, 6) of the plain states per revolution of the input."""
    S, chart, v = phase_tangent(traj)
    return to_plain_tangent(traj.model, S, chart, v[..., None])[..., 0]


def finite_difference_markers(build: Callable[[np.ndarray], Assembly], p, phases, rel_step: float = 1e-6):
    """Baseline: dx_marker/dp (T, M, 3, P) from central differences of full re-solves."""
    p = np.asarray(p, float)
    h = _steps(p, rel_step)
    cols = []
    for k in range(len(p)):
        xs = []
        for sgn in (1.0, -1.0):
            q = p.copy()
            q[k] += sgn * h[k]
            xs.append(solve(compile_assembly(build(q)), phases, check_rank=False).member(0).markers)
        cols.append((xs[0] - xs[1]) / (2 * h[k]))
    return np.stack(cols, -1)
