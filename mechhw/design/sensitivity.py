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
from mechhw.design.model import Model, Params, compile_assembly, stack_models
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
    dmarkers_dt: np.ndarray | None = None  # (T, M, 3) mm per input revolution (``velocity``)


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
                  traj: Trajectory | None = None, velocity: bool = False) -> Sensitivity:
    """ds/dp and dx_marker/dp at ``phases`` for the assembly ``build(p)``.

    ``traj`` may be passed when the motion at p is already solved at these phases;
    ``velocity`` also gives dx_marker/dt from the same factorization.
    """
    p = np.asarray(p, float)
    P = len(p)
    phases = np.asarray(phases, float)
    base = compile_assembly(build(p))
    if traj is None:
        traj = solve(base, phases, check_rank=False).member(0)
    else:
        traj = dataclasses.replace(traj, model=base)
    h = _steps(p, rel_step)
    pert = []
    for k in range(P):
        for sgn in (1.0, -1.0):
            q = p.copy()
            q[k] += sgn * h[k]
            pert.append(compile_assembly(build(q)))
    return ift(traj, stack_models(pert).params, h, velocity)


def type_sensitivities(typ, p, phases, rel_step: float = 1e-6, velocity: bool = False) -> Sensitivity:
    """``sensitivities`` for a mechanism type (``types.ParamType``) at p (P,), phases (T,) rev.

    The base and the 2P perturbed parameter sets come from the parameter matrix in one
    call (no Assembly, no compile), the base motion from the type's closed-form plan, then
    the same IFT (:func:`ift`). AssemblyError if the drawn pose or a phase does not
    assemble.
    """
    p = np.asarray(p, float)
    P = len(p)
    t = np.asarray(phases, float)
    h = _steps(p, rel_step)
    Q = np.repeat(p[None], 2 * P + 1, axis=0)
    k = np.arange(P)
    Q[1 + 2 * k, k] += h
    Q[2 + 2 * k, k] -= h
    params, ok = typ.params(Q)
    if not ok[0]:
        raise AssemblyError(f"{typ.name}: the drawn pose cannot be assembled")
    base = typ.model.with_params(params.take(np.array([0])))
    bp = base.params
    th = bp.drv_offset[:, None, :] + bp.drv_ratio[:, None, :] * TWO_PI * t[None, :, None]
    r = typ.runner.run(bp, th, typ.signs, spatial=True, residual=True, markers=True)
    size = max(1.0, float(np.abs(bp.points).max()), float(np.abs(bp.state0[..., :3]).max()))
    bad = r.bad[0] | ~(r.residual[0] <= 1e-9 * size)
    if bad.any():
        raise AssemblyError(f"{typ.name}: cannot assemble at phase {t[int(np.argmax(bad))]:.4f} rev")
    traj = Trajectory(base, t, r.states[0], r.markers[0])
    return ift(traj, params.take(np.arange(1, 2 * P + 1)), h, velocity)


def ift(traj: Trajectory, pert: Params, h: np.ndarray, velocity: bool = False) -> Sensitivity:
    """Eq. 4 for the solved motion ``traj`` (batch-1 model, T phases) of parameters p.

    ``pert``: the compiled parameters of p + h_k e_k and p - h_k e_k, in that order for
    k = 0..P-1 (2P members, same topology); ``h (P,)`` the steps. dC/dp by central
    differences of the constraints at the solved states (no re-solve); one batched
    factorization of dC/ds per phase serves all P right-hand sides (and dC/dt with
    ``velocity``).
    """
    base, phases, states = traj.model, traj.phases, traj.states
    T, P = len(phases), len(h)
    form, S, J, th, chart = state_jacobian(traj)
    # dC/dp at fixed states: all 2P perturbed parameter sets at all T states in one evaluation
    pp = pert.take(np.repeat(np.arange(2 * P), T))
    Srep = np.tile(S, (2 * P,) + (1,) * (S.ndim - 1))
    threp = pp.drv_offset + pp.drv_ratio * TWO_PI * np.tile(phases, 2 * P)[:, None]
    C, _ = form.evaluate(pp, Srep, threp, jac=False) if chart is None else form.evaluate(
        pp, Srep, threp, jac=False, base=np.tile(chart, (2 * P, 1, 1, 1)))
    C = C.reshape(P, 2, T, -1)
    rhs = ((C[:, 0] - C[:, 1]) / (2 * h[:, None, None])).transpose(1, 2, 0)  # (T, m, P)
    if velocity:
        dCdt = np.zeros((T, form.m, 1))
        dCdt[:, form.theta_rows(), 0] = -TWO_PI * base.params.drv_ratio[0]
        rhs = np.concatenate([rhs, dCdt], axis=2)
    sol = _pinv_apply(J, rhs)  # (T, n, P (+1))
    N, d = base.n_comp, form.dof
    dS_form = sol[..., :P].reshape(T, N, d, P)
    dS = to_plain_tangent(base, S, chart, dS_form)
    # markers: x = T_c + R_c x(p): explicit part by differences, implicit part via dS
    mk = marker_positions(base, states[None])[0]
    dmk = np.zeros(mk.shape + (P,))
    vel = None
    if len(base.marker_point):
        xs = marker_positions(base, np.broadcast_to(states, (2 * P,) + states.shape), pert)  # (2P, T, M, 3)
        xs = xs.reshape(P, 2, T, -1, 3)
        dmk = ((xs[:, 0] - xs[:, 1]) / (2 * h[:, None, None, None])).transpose(1, 2, 3, 0)
        mj = marker_state_jacobian(base, S, chart)
        dmk = dmk + mj @ _marker_dS(base, dS_form)
        if velocity:
            vel = (mj @ _marker_dS(base, sol[..., P:].reshape(T, N, d, 1)))[..., 0]
    return Sensitivity(base, phases, states, mk, dS, dmk, vel)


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
