"""Fit a mechanism's motion to a target curve (paper Sec. 4.2), and the query-then-optimize pipeline.

Objective (Eq. 2, sampled at the m target points)::

    F(theta) = 1 / (2 m) sum_j |S(x(p, s_(t_j))) - xhat_j|^2          [mm^2]

with ``x`` the marker of the assembly ``build(p)`` solved at input phase ``t_j`` (rev) and
``S(x) = scale R x + t`` the similarity that places the mechanism. ``theta`` = mechanism
parameters ``p`` (bounded by the type's ``lower, upper``) followed by the placement:
2-D targets ``(log scale, angle, tx, ty)`` (the marker's xy, rotation about z), 3-D targets
``(log scale, rotation vector (3,), t (3,))``; ``transform=False`` keeps the placement fixed
(e.g. when the tilt of the mechanism is itself a parameter, or the marker sits on a character
placed by the user). The placement is applied to the traced curve analytically; the placed
assembly for output files is :func:`place_assembly`.

Gradient (Eq. 3): ``dF/dp = 1/m sum_j (scale R (dx/dp + dx/ds ds/dp))^T r_j`` with ds/dp by
the implicit function theorem (``sensitivity.sensitivities``, Eq. 4), and the closed-form
derivatives of the placement. Two minimizers on variables scaled to comparable ranges, both
within the type's bounds: ``method="lbfgsb"`` (:func:`optimize`'s default) runs scipy's
L-BFGS-B, the BFGS quasi-Newton of the paper, on F and this gradient; ``method="trf"``
(:func:`synthesize`'s default) runs scipy's bounded trust-region Gauss-Newton
(``least_squares``) on the residuals of Eq. 2 with the same IFT Jacobians.

Correspondence (``fit``). With timing (``timing=True``) target point j belongs to phase
``t_j + shift``, the shift (the mechanism's start angle is arbitrary) one more variable,
re-chosen between runs by a search over the densely traced curve. Without timing each
target point's phase is a variable: the first run starts from the arc-length
correspondence with the best start offset (and direction), later runs from each target
point's closest point on the traced curve, alternating until F stops decreasing. A
re-pairing is kept only where it lowers F, so F never increases from run to run.

Units: mm, rad, phases in revolutions of the input.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
from scipy.optimize import minimize

from mechhw.design import mechanisms as mech
from mechhw.design.assembly import Assembly
from mechhw.design.fit import (  # noqa: F401  (trace, curve_distance and Infeasible are part of this module's API)
    N_CORR,
    N_DENSE,
    Infeasible,
    _placement_bounds,
    _placement_scales,
    _trf,
    arc_correspondence,
    best_shift,
    closest_correspondence,
    single_thread_blas,
    curve_distance,
    trace,
)
from mechhw.design.model import compile_assembly
from mechhw.design.placement import Similarity, place_assembly, rotation_derivatives
from mechhw.design.sensitivity import sensitivities, type_sensitivities
from mechhw.design.solver import solve
from mechhw.errors import AssemblyError

__all__ = [
    "OptimizeResult",
    "Similarity",
    "SynthesisResult",
    "curve_distance",
    "objective",
    "optimize",
    "place_assembly",
    "synthesize",
    "trace",
]

_INFEASIBLE = 1e12  # objective (normalized) returned for parameters that do not assemble


# ----- the objective ----------------------------------------------------------------------------------
class _Problem:
    """Eq. 2 and its gradient (Eq. 3). theta = [p (P), placement (0, 4 or 7), extra]; extra is
    nothing, one common phase shift (timing), or one phase per target point (no timing)."""

    def __init__(self, build, target, marker, transform, feasible, n_params, sim0: Similarity, rel_step,
                 extra: str = "none"):
        self.build, self.target, self.marker = build, target, marker
        self.m, self.dim = target.shape
        self.transform, self.feasible = transform, feasible
        self.P = n_params
        self.sim0 = sim0
        self.rel_step = rel_step
        self.extra = extra
        self.n_place = (4 if self.dim == 2 else 7) if transform else 0
        self.evaluations = 0
        self.param_type = None  # a types.ParamType: the fast path (set by optimize)
        # The placement is optimized about pivots: xw = s R (x - c0) + c1 + tau, c0 the start
        # curve's centroid (mechanism frame), c1 the target's. Rotating about the anchor
        # instead couples angle and translation badly when the curve is far from the anchor.
        self.c0 = np.zeros(self.dim)
        self.c1 = np.zeros(self.dim)

    def placement_vector(self, sim: Similarity) -> np.ndarray:
        """Optimization variables (log s, angle(s), tau) of a Similarity."""
        v = sim.to_vector()
        n = 1 + (1 if self.dim == 2 else 3)
        v[n:] = sim.t + sim.scale * sim.R @ self.c0 - self.c1
        return v

    def split(self, theta):
        p = theta[: self.P]
        if not self.transform:
            return p, self.sim0
        v = theta[self.P:self.P + self.n_place].copy()
        n = 1 + (1 if self.dim == 2 else 3)
        sim = Similarity.from_vector(v, self.dim)
        sim.t = self.c1 + v[n:] - sim.scale * sim.R @ self.c0
        return p, sim

    def phases(self, theta, base):
        e = theta[self.P + self.n_place:]
        if self.extra == "shift":
            return base + e[0]
        if self.extra == "phases":
            return e.copy()
        return base

    def marker_and_jacobian(self, p, phases, velocity=False):
        """Marker (m, d), dx/dp (m, d, P) and (if asked) dx/dt (m, d) per rev, mechanism frame."""
        if self.feasible is not None:
            reason = self.feasible(p)
            if reason:
                raise Infeasible(reason)
        t = np.mod(phases, 1.0)
        if self.param_type is not None:  # closed-form plan and the parameter matrix: no Assembly
            sens = type_sensitivities(self.param_type, p, t, rel_step=self.rel_step, velocity=velocity)
            k = sens.model.marker_names.index(self.marker)
            v = sens.dmarkers_dt[:, k, : self.dim] if velocity else None
            return sens.markers[:, k, : self.dim], sens.dmarkers_dp[:, k, : self.dim], v
        order = np.argsort(t, kind="stable")
        model = compile_assembly(self.build(p))
        traj = solve(model, t[order], check_rank=False).member(0)
        sens = sensitivities(self.build, p, t[order], rel_step=self.rel_step, traj=traj, velocity=velocity)
        k = sens.model.marker_names.index(self.marker)
        x = np.empty((self.m, 3))
        J = np.empty((self.m, 3, self.P))
        x[order] = sens.markers[:, k]
        J[order] = sens.dmarkers_dp[:, k]
        v = None
        if velocity:
            v = np.empty((self.m, 3))
            v[order] = sens.dmarkers_dt[:, k]
            v = v[:, : self.dim]
        return x[:, : self.dim], J[:, : self.dim], v

    def residuals(self, theta, base=None):
        """Residuals r (m * d,) mm of Eq. 2 and their Jacobian dr/dtheta (m * d, n)."""
        self.evaluations += 1
        p, sim = self.split(theta)
        ph = self.phases(theta, base)
        x, J, v = self.marker_and_jacobian(p, ph, velocity=self.extra != "none")
        sR = sim.scale * sim.R
        r = x @ sR.T + sim.t - self.target  # (m, d)
        m, d = r.shape
        blocks = [np.einsum("ed,mdp->mep", sR, J)]
        if self.transform:
            xc = x - self.c0
            dR = rotation_derivatives(theta[self.P:self.P + self.n_place], self.dim)
            blocks += [(xc @ sR.T)[..., None], np.einsum("kij,mj->mik", sim.scale * dR, xc),
                       np.broadcast_to(np.eye(d), (m, d, d))]
        if self.extra != "none":
            vw = v @ sR.T  # dr_j / dt_j
            if self.extra == "shift":
                blocks.append(vw[..., None])
            else:
                Jt = np.zeros((m, d, m))
                Jt[np.arange(m), :, np.arange(m)] = vw
                blocks.append(Jt)
        return r.ravel(), np.concatenate(blocks, axis=2).reshape(m * d, -1)

    def value_and_grad(self, theta, base=None):
        """F (mm^2) and dF/dtheta (Eq. 3) at the phases given by theta (and the base phases)."""
        r, Jr = self.residuals(theta, base)
        return 0.5 * float(r @ r) / self.m, Jr.T @ r / self.m


def objective(build, p, target, phases, marker: str = "P", similarity: Similarity | None = None,
              rel_step: float = 1e-6):
    """Eq. 2 value F (mm^2) and its IFT gradient dF/dp (P,) at fixed phases (m,) rev.

    target (m, d) mm; ``similarity`` places the mechanism (default identity).
    """
    target = np.asarray(target, float)
    sim = similarity or Similarity.identity(target.shape[1])
    prob = _Problem(build, target, marker, False, None, len(p), sim, rel_step)
    return prob.value_and_grad(np.asarray(p, float), np.asarray(phases, float))


@dataclasses.dataclass
class OptimizeResult:
    """Optimized parameters and placement.

    params (P,); similarity; phases (m,) rev: the correspondence of each target point (for
    timed targets the given phases plus ``phase_shift``); points (m, d) mm the placed marker
    at those phases; F, F0 (mm^2): Eq. 2 at the end / at the start (with the start's best
    correspondence); rms, max_error (mm): point-to-curve distance of the target points to the
    densely traced, placed curve (the timing-free error); curve (N_DENSE, d) that curve.
    """

    params: np.ndarray
    similarity: Similarity
    phases: np.ndarray
    phase_shift: float
    points: np.ndarray
    curve: np.ndarray
    F: float
    F0: float
    rms: float
    max_error: float
    rms0: float
    max_error0: float
    iterations: int
    evaluations: int
    seconds: float
    history: list
    message: str = ""


def optimize(build: Callable[[np.ndarray], Assembly], p0, lower, upper, target, marker: str = "P",
             timing: bool = False, phases=None, similarity: Similarity | None = None, transform: bool = True,
             feasible: Callable[[np.ndarray], str | None] | None = None, outer: int = 3, maxiter: int = 150,
             rel_step: float = 1e-6, time_limit: float | None = None, method: str = "lbfgsb",
             progress: Callable[[float, str], None] | None = None,
             cancel: Callable[[], bool] | None = None, param_type=None) -> OptimizeResult:
    """Minimize Eq. 2 over the parameters of any assembly builder (and its placement).

    build(p) -> Assembly; p0, lower, upper (P,) (use +-inf for unbounded); target (m, 2|3)
    mm; marker: the marker name of the assembly that should follow the target (on the
    mechanism or on a part it drives). timing: target point j is at phase ``phases[j]``
    (default j/m) up to a common shift; otherwise the correspondence is optimized too.
    similarity: initial placement (default identity); transform=False keeps it fixed.
    feasible(p) -> reason or None rejects parameters before solving (e.g. a type's check).
    outer: minimizer runs (``maxiter`` iterations each; residual evaluations for trf) alternating with re-pairing;
    time_limit (s): stop early (the best point so far is returned). method: ``"lbfgsb"``
    (the paper's quasi-Newton on F and its gradient, Eq. 3) or ``"trf"`` (scipy's bounded
    trust-region Gauss-Newton on the residuals of Eq. 2, with the same IFT Jacobians).
    progress(done, message): called after every evaluation with the fraction (0..1) of the
    budget used (evaluations of ``outer * maxiter``, or time of ``time_limit``) and the best
    F so far; cancel() -> True stops at the next evaluation like the time limit does (the
    best point so far is returned, ``message`` "cancelled"). param_type: the same mechanism
    as a ``types.ParamType`` (same parameter order): motions, traces and IFT sensitivities
    then come from its closed-form plan and parameter matrix, with no Assembly per
    evaluation (``build`` is still what the result describes).
    """
    if method not in ("lbfgsb", "trf"):
        raise ValueError(f"method must be 'lbfgsb' or 'trf', got {method!r}")
    t_start = time.perf_counter()

    def stop() -> bool:
        """Out of time, or the caller cancelled."""
        over = time_limit is not None and time.perf_counter() - t_start > time_limit
        return over or (cancel is not None and bool(cancel()))

    def report(run: int, F_best: float) -> None:
        if progress is not None:
            done = prob.evaluations / max(1, outer * maxiter)
            if time_limit:
                done = max(done, (time.perf_counter() - t_start) / time_limit)
            progress(min(done, 0.99), f"run {run + 1}/{outer}: F {F_best:.4g} mm^2")

    target = np.asarray(target, float)
    if target.ndim != 2 or target.shape[1] not in (2, 3) or len(target) < 3:
        raise ValueError(f"target must be (m, 2|3) with m >= 3, got {target.shape}")
    m, dim = target.shape
    p0 = np.asarray(p0, float)
    lower = np.broadcast_to(np.asarray(lower, float), p0.shape)
    upper = np.broadcast_to(np.asarray(upper, float), p0.shape)
    P = len(p0)
    sim0 = similarity or Similarity.identity(dim)
    if sim0.dim != dim:
        raise ValueError(f"a {sim0.dim}-D placement for a {dim}-D target")
    extra = "shift" if timing else "phases"
    prob = _Problem(build, target, marker, transform, feasible, P, sim0, rel_step, extra)
    prob.param_type = param_type

    def tracer(p, steps):
        """The marker path (steps, 3) mm at phases k/steps."""
        if param_type is None:
            return trace(build, p, marker, steps=steps)
        r = param_type.simulate(np.asarray(p, float)[None], steps)
        if not r.ok[0]:
            raise AssemblyError(f"{param_type.name}: {r.failures[0]}")
        return r.marker(marker)[0]

    span = float(np.max(np.ptp(target, axis=0)))
    t_given = None if not timing else (np.arange(m) / m if phases is None else np.asarray(phases, float))
    if transform:
        prob.c0 = tracer(np.clip(p0, lower, upper), N_CORR)[:, :dim].mean(0)
        prob.c1 = target.mean(0)
    place0 = prob.placement_vector(sim0) if transform else np.zeros(0)
    # variable scaling: a unit step of z is ~5 % of a parameter's range / of the target's span
    rng_p = np.where(np.isfinite(upper - lower), upper - lower, np.maximum(np.abs(p0), 1.0) * 2.0)
    n_extra = 1 if timing else m
    D = np.concatenate([0.05 * rng_p, _placement_scales(dim, span) if transform else [], np.full(n_extra, 0.01)])
    plo, phi_ = _placement_bounds(place0, dim) if transform else (np.zeros(0), np.zeros(0))
    lo_all = np.concatenate([lower, plo, np.full(n_extra, -np.inf)])
    hi_all = np.concatenate([upper, phi_, np.full(n_extra, np.inf)])

    def dense(theta_, steps=N_DENSE):
        p, sim = prob.split(theta_)
        return sim.apply(tracer(p, steps)[:, :dim])

    def correspond(theta_, first):
        """theta with its extra block set from the densely traced curve, and that curve."""
        c = dense(theta_, N_CORR)
        if timing:
            e = [best_shift(c, target, t_given)]
        else:
            e = arc_correspondence(c, target) if first else closest_correspondence(c, target)
        return np.concatenate([theta_[: P + prob.n_place], e]), c

    if feasible is not None and feasible(np.clip(p0, lower, upper)):
        raise Infeasible(f"start parameters: {feasible(np.clip(p0, lower, upper))}")
    theta, _ = correspond(np.concatenate([np.clip(p0, lower, upper), place0]), True)
    F, _ = prob.value_and_grad(theta, t_given)
    F0 = F
    d0 = curve_distance(target, dense(theta))
    history = [F]
    iterations = 0
    message = ""
    scale_F = max(span, 1e-9) ** 2
    for it in range(outer):
        best = {"F": F, "theta": theta.copy()}
        theta_start = theta.copy()

        def fun(z):
            th = theta_start + D * z
            if stop():
                return best["F"] / scale_F, np.zeros_like(z)  # out of time: L-BFGS-B stops here
            try:
                f, g = prob.value_and_grad(th, t_given)
            except (AssemblyError, Infeasible, np.linalg.LinAlgError):
                return _INFEASIBLE, np.zeros_like(z)
            if f < best["F"]:
                best["F"], best["theta"] = f, th.copy()
            report(it, best["F"])
            return f / scale_F, g * D / scale_F

        zlo, zhi = (lo_all - theta_start) / D, (hi_all - theta_start) / D
        if method == "lbfgsb":
            zb = [(None if not np.isfinite(a_) else a_, None if not np.isfinite(b_) else b_) for a_, b_ in zip(zlo, zhi)]
            opts = dict(maxiter=maxiter, ftol=1e-14, gtol=1e-12, maxcor=30)
            res = minimize(fun, np.zeros(len(theta)), jac=True, method="L-BFGS-B", bounds=zb, options=opts)
            iterations += int(res.nit)
        else:
            with single_thread_blas():  # tiny dense problems: BLAS threads only contend
                res = _trf(prob, theta_start, D, zlo, zhi, t_given, best, scale_F, maxiter, stop,
                           lambda it=it: report(it, best["F"]))
            iterations += int(res.nfev)
        message = str(res.message)
        theta = best["theta"]
        if cancel is not None and cancel():  # cancelled: no re-pairing, finish with the best point
            F = best["F"]
            history.append(F)
            break
        # re-pair: a target point may have a closer point on another part of the curve
        theta_new, c = correspond(theta, False)
        try:
            F_new, _ = prob.value_and_grad(theta_new, t_given)
        except (AssemblyError, Infeasible):
            F_new = np.inf
        if F_new < best["F"]:
            theta = theta_new
        else:
            F_new = best["F"]
        improved = history[-1] - F_new
        F = F_new
        history.append(F)
        if improved <= 1e-6 * max(history[-2], 1e-300) or stop():
            break
    if cancel is not None and cancel():
        message = "cancelled"
    p, sim = prob.split(theta)
    ph = np.mod(prob.phases(theta, t_given), 1.0)
    x, _, _ = prob.marker_and_jacobian(p, ph)
    c = dense(theta)
    d = curve_distance(target, c)
    shift = float(np.mod(theta[-1], 1.0)) if timing else 0.0
    if progress is not None:
        progress(1.0, f"done: F {F:.4g} mm^2")
    return OptimizeResult(p.copy(), sim, ph, shift, sim.apply(x), c, F, F0, float(np.sqrt((d**2).mean())),
                          float(d.max()), float(np.sqrt((d0**2).mean())), float(d0.max()), iterations,
                          prob.evaluations, time.perf_counter() - t_start, history, message)


# ----- query + optimize -----------------------------------------------------------------------------
@dataclasses.dataclass
class Candidate:
    """One database match and (if refined) its optimized version."""

    match: object  # database.Match
    result: OptimizeResult | None = None
    error: str | None = None  # why the refinement failed

    @property
    def type(self) -> str:
        return self.match.type

    @property
    def rms(self) -> float:
        return self.result.rms if self.result else self.seed_rms

    @property
    def max_error(self) -> float:
        return self.result.max_error if self.result else self.seed_max

    seed_rms: float = float("nan")
    seed_max: float = float("nan")


@dataclasses.dataclass
class SynthesisResult:
    """The best candidate first; timings in s."""

    target: np.ndarray
    candidates: list
    query_seconds: float
    optimize_seconds: float

    @property
    def best(self) -> Candidate:
        return self.candidates[0]

    def assembly(self, k: int = 0, real_gears: bool = True, module: float | None = None) -> Assembly:
        """The placed assembly of candidate k (its marker ``P`` traces the fitted curve).

        ``real_gears``: a geared type gets integer teeth on one module, ``module`` mm in the
        world (default: the one that meshes its drawn distance), and an idler for a positive
        ratio (``gears.geared_types.real_gears``; the motion is unchanged); where no idler
        fits, its gears stay the pitch circles of the type.
        """
        from mechhw.design.gears.geared_types import real_gears as with_teeth
        from mechhw.errors import GearError

        c = self.candidates[k]
        mt = mech.get(c.type)
        r = c.result
        p, sim, shift = (c.match.params, c.match.similarity, 0.0) if r is None else (r.params, r.similarity,
                                                                                     r.phase_shift)
        asm = mt.build_fn(p)  # checked by the optimizer's feasibility test (the type's general check)
        if real_gears and mt.gear_ratio is not None:
            try:
                asm = with_teeth(c.type, p, None if module is None else module / sim.scale).assembly
            except GearError:
                pass
        return place_assembly(asm, sim, shift)


def type_problem(type_name: str):
    """(build, feasible, lower, upper) for a built-in or registered file-defined type: the
    unchecked builder (the sensitivities perturb parameters by 1e-6 relative, which must not
    trip the margins) and the type's check as the feasibility test: a built-in type's
    hand-written one (it is faster, and every curve the database stores passes it: the
    exploration's margins are tightened by ``database.CHECK_ALLOWANCE``), the general
    check (``types.ParamType.check``, 720 phases) for a type defined in a file."""
    mt = mech.get(type_name)
    return mt.build_fn, mt.check, mt.lower, mt.upper


def param_type(type_name: str):
    """The type as a ``types.ParamType`` (the general path of :func:`optimize`: built in or
    registered from a file), or None for a type with a closed form only."""
    from mechhw.design import types as ty

    try:
        return ty.get(mech.ALIASES.get(type_name, type_name))
    except KeyError:
        return None


def synthesize(target, db=None, types=None, k: int = 5, gearbox=None, timing: bool = False, phases=None,
               anchor=None, refine: int | None = None, time_limit: float = 8.0, quick_iter: int = 20,
               maxiter: int = 150, outer: int = 3, method: str = "trf",
               progress: Callable[[float, str], None] | None = None,
               cancel: Callable[[], bool] | None = None) -> SynthesisResult:
    """Query the motion database ``db`` for a target curve (m, 2) mm and optimize the best matches.

    The k best distinct-type matches (``database.query``, ``per_type=1``); the first
    ``refine`` (default all) get a short optimization (``quick_iter`` iterations of
    ``method``; for ``"trf"`` an iteration is one residual evaluation) and the best of them
    is optimized further (``maxiter``, ``outer``), everything within ``time_limit`` seconds.
    Candidates are returned sorted by their final rms distance to the target. ``method``
    as in :func:`optimize`; the default here is ``"trf"`` (Gauss-Newton on the residuals of
    Eq. 2 with the IFT Jacobians: 10-20x fewer solves than L-BFGS-B in the benchmarks).
    progress(done, message) gets the fraction (0..1) of the work done (each quick run one
    share, the final run one more); cancel() -> True stops the optimizations at their next
    evaluation and skips the rest (the candidates keep what they had).
    """
    from mechhw.design import database

    if db is None:
        raise ValueError("synthesize needs a MotionDatabase: mechhw.synthesize() or "
                         "mechhw.files.database.default_database() gives the default one")
    target = np.asarray(target, float)
    t0 = time.perf_counter()
    matches = database.query(db, target, k=k, anchor=anchor, gearbox=gearbox, types=types, per_type=1)
    tq = time.perf_counter() - t0
    cands = []
    for m in matches:
        d = curve_distance(target, m.curve)
        cands.append(Candidate(m, seed_rms=float(np.sqrt((d**2).mean())), seed_max=float(d.max())))
    t1 = time.perf_counter()
    todo = cands[: (len(cands) if refine is None else refine)]

    shares = len(todo) + 1

    def run(c, p0, sim, iters, n_outer, limit, share):
        build, feasible, lo, hi = type_problem(c.type)
        sub = None if progress is None else (lambda d, msg: progress((share + d) / shares, f"{c.type}: {msg}"))
        try:
            return optimize(build, p0, lo, hi, target, marker=mech.get(c.type).marker, timing=timing, phases=phases,
                            similarity=sim, feasible=feasible, maxiter=iters, outer=n_outer, time_limit=limit,
                            method=method, progress=sub, cancel=cancel, param_type=param_type(c.type))
        except (AssemblyError, Infeasible) as e:
            c.error = str(e)
            return None

    quick = 0.5 * time_limit / max(1, len(todo))
    cancelled = (lambda: False) if cancel is None else cancel
    for j, c in enumerate(todo):
        if cancelled():
            break
        c.result = run(c, c.match.params, c.match.similarity, quick_iter, 1, quick, j)
    done = [c for c in todo if c.result is not None]
    if done and not cancelled():
        c = min(done, key=lambda c: c.result.rms)
        left = time_limit - (time.perf_counter() - t1)
        if left > 0.2:
            r0 = c.result
            r = run(c, r0.params, r0.similarity, maxiter, outer, left, len(todo))
            if r is not None and r.rms <= r0.rms:
                r.F0, r.rms0, r.max_error0 = r0.F0, r0.rms0, r0.max_error0
                r.iterations += r0.iterations
                r.evaluations += r0.evaluations
                r.seconds += r0.seconds
                c.result = r
    to = time.perf_counter() - t1
    if progress is not None:
        progress(1.0, "cancelled" if cancelled() else "done")
    cands.sort(key=lambda c: c.rms)
    return SynthesisResult(target, cands, tq, to)


def timed_assembly(res: SynthesisResult, phases, k: int = 0, module: float | None = None,
                   gear_module: float | None = None, recompute: bool = False):
    """Candidate k of an untimed synthesis plus the non-circular pair that gives the target's
    timing (``gears.timing``): returns (Assembly, TimingPair). phases (m,) rev: when each
    target point should be reached; ``module`` mm: the timing pair's teeth; ``gear_module``:
    the mechanism's own gears (``SynthesisResult.assembly``). The placed assembly runs
    ``phase_shift`` ahead of the optimized mechanism, so its correspondences are
    ``result.phases - phase_shift``; with ``recompute`` (parameters changed since the fit)
    they are found again on the simulated curve."""
    from mechhw.design.gears import timing as tm
    from mechhw.design.gears.noncircular import DEFAULT_MODULE
    from mechhw.design.solver import simulate

    c = res.candidates[k]
    if c.result is None:
        raise Infeasible(f"{c.type}: not optimized ({c.error or 'no result'}), so it has no correspondence to time")
    asm = res.assembly(k, module=gear_module)
    corr = c.result.phases - c.result.phase_shift
    if recompute or not tm.is_monotone(corr, phases):  # the fit's closest points double back: pass them in order
        curve = simulate(asm, steps=720).marker(mech.get(c.type).marker)[:, : res.target.shape[1]]
        corr = tm.monotone_correspondence(curve, res.target, phases)
    tp = tm.fit_pair(tm.timing_profile(corr, phases), module or DEFAULT_MODULE)
    return tm.timed_assembly(asm, simulate(asm, steps=36), tp), tp
