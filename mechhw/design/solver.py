"""Simulate assemblies over the input driver's cycle (paper Sec. 3.2).

Per phase step the solver minimizes 1/2 C^T C (Eq. 1). Planar assemblies go through a
compiled closed-form plan (``plan``) wherever the topology allows; the rest is solved by
Gauss-Newton with analytic dC/ds, warm-started by a secant predictor from the previous
step, with step halving when a step does not converge or jumps. Each step is the
least-squares solution of J dx = -C by a reduced QR of the column-equilibrated J
(``lstsq_step``; no normal equations, so the accuracy follows cond(J), not its square).
Redundant but consistent rows (every planar linkage written in 3-D) are fine as long as
J has full column rank: the step is then the paper's pseudo-inverse step.

The drawn pose selects the assembly branch; phase 0 is reached from it by continuation;
a branch jump is never accepted silently. Diagnoses are typed errors:
``OverConstrained`` (non-zero minimum), ``UnderConstrained`` (rank-deficient Jacobian:
which components and DOFs are free), ``LockUp`` (cannot assemble past a phase).
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np

from mechhw.design.assembly import Assembly
from mechhw.design.constraints import Planar, Spatial, dense, plain_states, rechart
from mechhw.design.model import Model, Params, compile_assembly, compile_batch
from mechhw.design import sweep
from mechhw.design.plan import PlanRunner, build_plan
from mechhw.design.plan_program import cycle_angles
from mechhw.errors import LockUp, OverConstrained, UnderConstrained

TWO_PI = 2.0 * np.pi
PATH_STEP = np.deg2rad(5.0)  # continuation step from the drawn pose to phase 0
MAX_HALVINGS = 10


@dataclasses.dataclass
class Trajectory:
    """One assembly over a cycle. Positions mm, angles rad, phases in input revolutions."""

    model: Model
    phases: np.ndarray  # (T,)
    states: np.ndarray  # (T, N, 6): (x, y, z, gamma, beta, alpha), alpha unwrapped
    markers: np.ndarray  # (T, M, 3)
    form_states: np.ndarray | None = None  # (T, N, d) the solver's own coordinates
    chart: np.ndarray | None = None  # (T, N, 3, 3) their gimbal-free charts (spatial models)

    def marker(self, name: str) -> np.ndarray:
        """World positions (T, 3) mm of marker ``name`` at every phase."""
        names = self.model.marker_names
        if name not in names:
            raise KeyError(f"no marker {name!r} (markers: {', '.join(names) or 'none'})")
        return self.markers[:, names.index(name)]

    def state(self, component: str) -> np.ndarray:
        """States (T, 6) = (x, y, z mm, gamma, beta, alpha rad) of ``component``; R = Rx Ry Rz."""
        names = self.model.comp_names
        if component not in names:
            raise KeyError(f"no component {component!r} (components: {', '.join(names)})")
        return self.states[:, names.index(component)]


@dataclasses.dataclass
class BatchResult:
    """B assemblies of one topology. Failed members have ``ok`` False and NaN as data."""

    model: Model
    phases: np.ndarray  # (T,)
    states: np.ndarray  # (B, T, N, 6)
    markers: np.ndarray  # (B, T, M, 3)
    ok: np.ndarray  # (B,) bool
    failures: list  # per member: None or the AssemblyError
    form_states: np.ndarray | None = None  # (B, T, N, d)
    charts: np.ndarray | None = None  # (B, T, N, 3, 3), spatial models only

    @property
    def errors(self) -> list[str | None]:
        return [None if f is None else str(f) for f in self.failures]

    def member(self, b: int) -> Trajectory:
        if not self.ok[b]:
            raise self.failures[b]
        fs = None if self.form_states is None else self.form_states[b]
        ch = None if self.charts is None else self.charts[b]
        return Trajectory(self.model, self.phases, self.states[b], self.markers[b], fs, ch)


# ----- public API ------------------------------------------------------------------------
def cycle_phases(steps: int) -> np.ndarray:
    return np.arange(steps) / steps


def simulate(assembly: Assembly | Model, phases=None, steps: int = 360) -> Trajectory:
    """Simulate one assembly at ``phases`` (revolutions of the input; default k/steps)."""
    model = assembly if isinstance(assembly, Model) else compile_assembly(assembly)
    if model.params.batch != 1:
        raise ValueError("simulate() takes one assembly; use simulate_batch")
    res = solve(model, cycle_phases(steps) if phases is None else phases)
    return res.member(0)


def simulate_batch(assemblies: list[Assembly] | Model, phases) -> BatchResult:
    """Simulate B assemblies of one topology at once; failures are reported per member."""
    model = assemblies if isinstance(assemblies, Model) else compile_batch(list(assemblies))
    return solve(model, phases, check_rank=False)


def marker_positions(model: Model, states: np.ndarray, params: Params | None = None) -> np.ndarray:
    """World positions (B, ..., M, 3) mm of the markers from full states (B, ..., N, 6)."""
    return sweep.marker_points(model, states, params)


def solve(model: Model, phases, check_rank: bool = True, closed_form: bool = True) -> BatchResult:
    """Core: solve every member of ``model.params`` at ``phases`` (T,) revolutions.

    ``closed_form=False`` forces Newton everywhere (used to cross-check the plan).
    """
    t = np.ascontiguousarray(phases, dtype=float)  # at least 1-D
    if t.ndim != 1 or not len(t):
        raise ValueError(_BAD_PHASES)
    prep = prepare(model)
    if closed_form and prep.complete:
        return _solve_plan(model, prep, t, check_rank)
    if not np.isfinite(t).all():
        raise ValueError(_BAD_PHASES)
    return _Solver(model, closed_form).run(t, check_rank)


_BAD_PHASES = "phases must be a non-empty 1-D array of finite numbers"


def solve_at(model: Model, guess: np.ndarray, phases, base: np.ndarray | None = None) -> np.ndarray:
    """Plain states (T, N, 6) at ``phases`` near a guess on the same branch (batch 1).

    ``guess`` is in the solver's own coordinates: planar (T, N, 3) for planar models, else
    charted spatial (T, N, 6) with its chart ``base`` (T, N, 3, 3) (``sensitivity``
    produces both). Used for the neighbours t +- h that dynamics differentiates: the
    closed-form plan evaluates them directly with the drawn-pose branch, Newton corrects
    the guess otherwise.
    """
    s = _Solver(model)
    t = np.asarray(phases, float)
    T = len(t)
    th = s.theta(t)[0]  # (T, ndrv)
    if s.complete:
        r = s.runner.run(model.params, th[None], s.signs, spatial=True, residual=True)
        bad = s.check_residual(r)
        if bad.any():
            raise LockUp(float(t[np.argmax(bad[0])]), "cannot assemble")
        return r.states[0]
    rep = _Solver(model.with_params(_repeat(model.params, T)))
    # tight: dynamics takes second differences of these states over a small h
    rep.scale, rep.tol = np.repeat(s.scale, T), np.repeat(s.tol, T) * 1e-4
    if rep.base is not None:
        if base is None:
            guess = rep.rechart(np.arange(T), guess)
        else:
            rep.base = base.copy()
    S, err, conv = rep.newton(np.arange(T), guess, th, maxit=20)
    if not conv.all():
        raise LockUp(float(t[np.argmin(conv)]), "cannot assemble")
    return rep.to_spatial(S, rep.p) if rep.base is None else plain_states(S, rep.base)


# ----- implementation --------------------------------------------------------------------
@dataclasses.dataclass
class Prepared:
    """What the solver derives once from a compiled model and reuses on every solve.

    ``form`` the constraint rows (Planar or Spatial); ``plan`` the closed-form plan (planar
    models) or None, ``runner`` its PlanRunner, ``complete`` whether it places every
    component; ``signs`` its drawn-pose branch signs per member; ``scale`` (B,) the length
    scale of each member (mm) for tolerances, ``tol`` (B,) the residual tolerance (mm);
    ``drivers`` the drivers' offsets, ratios and drawn angles, each (B, ndrv) rad,
    contiguous; ``bound`` the plan program's fixed arguments (``PlanRunner.bind``);
    ``rank_checked``: member 0's Jacobian at the drawn pose has been proved to
    have full column rank.
    """

    form: object
    plan: object
    signs: object
    scale: np.ndarray
    rank_checked: bool = False
    runner: PlanRunner | None = None
    complete: bool = False
    tol: np.ndarray | None = None
    drivers: tuple = ()
    bound: tuple = ()


# Prepared data per compiled model, held by the solver (the Model itself stays a plain
# value); entries go when their model does.
_PREPARED: "weakref.WeakKeyDictionary[Model, Prepared]" = weakref.WeakKeyDictionary()


def prepare(model: Model) -> Prepared:
    """The solver's derived data for ``model`` (built on first use, then reused)."""
    prep = _PREPARED.get(model)
    if prep is None:
        p = model.params
        form = Planar(model) if model.planar else Spatial(model)
        plan = build_plan(model) if model.planar else None
        runner = PlanRunner(model, plan) if plan is not None else None
        signs = runner.branch_signs(p) if plan is not None else None
        scale = _scale(p)
        c = np.ascontiguousarray
        drivers = (c(p.drv_offset, float), c(p.drv_ratio, float), c(p.state0[:, model.drv_comp, 5], float))
        tol = 1e-9 * scale
        bound = runner.bind(p, signs, tol) if plan is not None else ()
        prep = _PREPARED[model] = Prepared(form, plan, signs, scale, runner=runner, tol=tol, drivers=drivers,
                                           complete=plan is not None and plan.complete, bound=bound)
    return prep


def _solve_plan(model: Model, prep: Prepared, t: np.ndarray, check_rank: bool) -> BatchResult:
    """``solve`` where the closed-form plan places every component: one compiled run.

    The drawn pose, the path from it to phase 0 and the cycle go through the plan at
    once; states and markers are views of the cycle's part. Only members that fail (and
    the first rank check of a model) go on to the diagnosis.
    """
    p, B = model.params, model.params.batch
    th_all, npath, ordered = cycle_angles(t, *prep.drivers, PATH_STEP)
    if npath < 0:
        raise ValueError(_BAD_PHASES)
    r = prep.runner.run(p, th_all, prep.signs, spatial=True, unwrap=ordered, residual=True, markers=True,
                        bound=prep.bound)
    S6, markers, first, failed = r.states[:, 1 + npath:], r.markers[:, 1 + npath:], r.first, r.failed
    failures: list = [None] * B
    if not failed and (prep.rank_checked or not check_rank):
        return BatchResult(model, t, S6, markers, np.ones(B, bool), failures)
    s = _Solver(model)
    s.start_checks(failures, r.states[:, 0][..., [0, 1, 5]], first != 0, th_all[:, 0], check_rank)
    for b in np.flatnonzero(first > 0) if failed else ():
        k = int(first[b])
        failures[b] = s.lockup_error(b, t, k - 1 - npath, r.states[b, k][..., [0, 1, 5]], th_all[b, k])
    ok = first < 0
    if failed:
        S6[~ok] = np.nan
        markers[~ok] = np.nan
    return BatchResult(model, t, S6, markers, ok, failures)


def _scale(p: Params) -> np.ndarray:
    """(B,) a length scale per member for tolerances (mm)."""
    ext = np.concatenate([np.abs(p.points).reshape(p.batch, -1), np.abs(p.state0[..., :3]).reshape(p.batch, -1)], 1)
    return np.maximum(1.0, ext.max(1))


class _Solver:
    def __init__(self, model: Model, closed_form: bool = True):
        self.model = model
        self.p = model.params
        self.prepared = prep = prepare(model)
        self.form, self.plan = prep.form, prep.plan
        if not closed_form:
            self.plan = None
        self.B = self.p.batch
        self.scale = prep.scale
        self.tol = prep.tol  # residual tolerance per member (mm / rad*mm)
        self.runner = prep.runner if self.plan is not None else None
        self.signs = prep.signs if self.runner else None
        d = self.form.dof
        known = self.plan.known if self.plan is not None else np.zeros(model.n_comp, bool)
        self.free_cols = np.flatnonzero(np.repeat(~known, d))
        self.complete = self.plan is not None and self.plan.complete
        # spatial models: per-member, per-component charts against gimbal lock (rechart)
        self.movable = None if model.planar else model.chartable()
        self.base = None if model.planar else np.broadcast_to(np.eye(3), (self.B, model.n_comp, 3, 3)).copy()

    # driver angles (B, T, ndrv) at phases t
    def theta(self, t: np.ndarray, p: Params | None = None) -> np.ndarray:
        p = p or self.p
        return p.drv_offset[:, None, :] + p.drv_ratio[:, None, :] * TWO_PI * t[None, :, None]

    def to_form(self, S6):
        return Planar.from_spatial(S6) if self.model.planar else S6

    def to_spatial(self, S, p: Params):
        if not self.model.planar:
            return S
        tmpl = p.state0.reshape((p.batch,) + (1,) * (S.ndim - 3) + p.state0.shape[1:])
        return Planar.to_spatial(S, tmpl)

    def run(self, t: np.ndarray, check_rank: bool) -> BatchResult:
        """Continuation from the drawn pose over phases t (T,): Newton, with the plan's
        components filled in closed form (a complete plan goes through ``_solve_plan``)."""
        m, p, B = self.model, self.p, self.B
        T = len(t)
        failures: list = [None] * B
        th_cycle = self.theta(t)  # (B, T, ndrv)
        th_drawn = p.state0[:, m.drv_comp, 5]  # (B, ndrv)
        npath = int(np.ceil(np.max(np.abs(th_cycle[:, 0] - th_drawn)) / PATH_STEP)) if B else 0
        lam = np.arange(1, npath + 1) / npath if npath else np.zeros(0)  # (0, 1], npath steps
        th_path = th_drawn[:, None] + lam[None, :, None] * (th_cycle[:, :1] - th_drawn[:, None])
        # the drawn pose, projected onto the constraints (driver held at its drawn angle)
        S_drawn, ok0 = self.assemble(self.to_form(p.state0), th_drawn)
        self.start_checks(failures, S_drawn, ok0, th_drawn, check_rank)
        S_cycle = np.zeros((B, T) + S_drawn.shape[1:])
        charts = None if self.base is None else np.zeros((B, T) + self.base.shape[1:])
        ok = ok0.copy()
        S = S_drawn.copy()
        vel = np.full_like(S.reshape(B, -1), np.nan)
        th_prev = th_drawn.copy()
        for k, th in enumerate(np.concatenate([th_path, th_cycle], axis=1).transpose(1, 0, 2)):
            idx = np.flatnonzero(ok)
            if not len(idx):
                break
            Sn, vn, okn = self.advance(idx, S[idx], vel[idx], th_prev[idx], th[idx])
            S[idx], vel[idx] = self.rechart(idx, Sn), vn
            for b in idx[~okn]:
                failures[b] = failures[b] or self.lockup_error(b, t, k - npath, S[b], th[b])
            ok[idx] = okn
            th_prev = th
            if k >= npath:
                S_cycle[:, k - npath] = S
                if charts is not None:
                    charts[:, k - npath] = self.base
        okm = np.array([f is None for f in failures])
        S6 = self.to_spatial(S_cycle, p) if charts is None else plain_states(S_cycle, charts)
        markers = marker_positions(m, S6)
        if not okm.all():
            S6[~okm] = np.nan
            for a in (S_cycle, charts, markers):
                if a is not None:
                    a[~okm] = np.nan
        return BatchResult(m, t, S6, markers, okm, failures, S_cycle, charts)

    # ----- pieces --------------------------------------------------------------------------
    def start_checks(self, failures, S_drawn, ok0, th_drawn, check_rank: bool) -> None:
        """Diagnose members that cannot be assembled; rank test (once per model) on member 0."""
        for b in np.flatnonzero(~ok0):
            failures[b] = self.diagnose_start(b, S_drawn[b], th_drawn[b])
        if check_rank and ok0[0] and not self.prepared.rank_checked:
            self.check_rank(S_drawn[:1], th_drawn[:1])
            self.prepared.rank_checked = True

    def eval(self, p: Params, S, th, jac=True, idx=None):
        if self.base is None:
            return self.form.evaluate(p, S, th, jac)
        return self.form.evaluate(p, S, th, jac, base=self.base if idx is None else self.base[idx])

    def rechart(self, idx, S):
        """Fold tilts of members idx into their charts (spatial only); returns the new S."""
        if self.base is None:
            return S
        S, self.base[idx] = rechart(S, self.base[idx], self.movable)
        return S

    def assemble(self, S0, th):
        """Project states S0 (B, N, d) onto the constraints at driver angles th (B, ndrv)."""
        if self.complete:
            r = self.runner.run(self.p, th[:, None], self.signs)
            S, bad = r.states[:, 0], r.bad
            C, _ = self.eval(self.p, S, th, jac=False)
            return S, (~bad[:, 0]) & (np.abs(C).max(1) <= self.tol)
        S0 = self.rechart(np.arange(self.B), S0)
        S, err, conv = self.newton(np.arange(self.B), S0, th, maxit=60)
        return S, conv

    def fill_known(self, idx, S, th):
        """Overwrite the plan-reachable components of S (b, N, d) at angles th (b, ndrv)."""
        if self.plan is None or not self.plan.known.any():
            return S
        p = self.p.take(idx)
        return self.runner.run(p, th[:, None], self.signs[idx], S[:, None]).states[:, 0]

    def newton(self, idx, S, th, maxit=12):
        """Gauss-Newton on the free columns for members idx. Returns S, max|C|, converged."""
        p = self.p.take(idx)
        S = self.fill_known(idx, S.copy(), th)
        tol = self.tol[idx]
        b = len(idx)
        Sf = S.reshape(b, -1)
        fc = self.free_cols
        err = np.full(b, np.inf)
        conv = np.zeros(b, bool)
        for _ in range(maxit):
            C, vals = self.eval(p, S, th, idx=idx)
            err = np.abs(C).max(1)
            bad = ~np.isfinite(err)
            conv = (err <= tol) & ~bad
            act = np.flatnonzero(~conv & ~bad)
            if not len(act):
                break
            dx = lstsq_step(dense(self.form, vals[act])[:, :, fc], C[act])
            if dx is None:
                break
            Sf[np.ix_(act, fc)] += dx
        return S, err, conv

    def tangent(self, idx, S, th0, th1):
        """Predictor increment (b, n) for the step th0 -> th1 where no secant is known yet.

        The plan-reachable components are moved to th1 exactly; the others take one
        Gauss-Newton step from there (for a step from a solution this is the IFT tangent
        J ds = -dC/dtheta dtheta, to first order).
        """
        p = self.p.take(idx)
        S1 = self.fill_known(idx, S.copy(), th1)
        C, vals = self.eval(p, S1, th1, idx=idx)
        ds = lstsq_step(dense(self.form, vals)[:, :, self.free_cols], C)
        out = (S1 - S).reshape(len(idx), -1)
        if ds is not None:
            out[:, self.free_cols] += ds
        return out

    def advance(self, idx, S, vel, th0, th1):
        """Continue members idx from driver angles th0 to th1 (b, ndrv); adaptive halving.

        ``vel`` (b, n) is ds/dlambda (lambda = first driver angle) from the previous step,
        NaN where unknown (then the IFT tangent predicts). A trial that does not converge,
        or whose corrector moves further than half the predicted step (a branch jump), is
        retried with half the step; after 2^-MAX_HALVINGS of the step a member has failed.
        Returns S, vel, ok.
        """
        b = len(idx)
        S, vel = S.copy(), vel.copy()
        frac = np.zeros(b)  # progress from th0 (0) to th1 (1)
        h = np.ones(b)  # trial step as a fraction of the full step
        ok = np.ones(b, bool)
        while True:
            act = np.flatnonzero(ok & (frac < 1.0))
            if not len(act):
                return S, vel, ok
            f0 = frac[act]
            f1 = np.minimum(1.0, f0 + h[act])
            d = th1[act] - th0[act]
            ta, tb = th0[act] + f0[:, None] * d, th0[act] + f1[:, None] * d
            Sa = S[act]
            dlam = (tb - ta)[:, 0]
            flat = Sa.reshape(len(act), -1)
            known = np.isfinite(vel[act, 0])
            inc = np.where(known[:, None], vel[act] * dlam[:, None], 0.0)
            if not known.all():
                u = np.flatnonzero(~known)
                inc[u] = self.tangent(idx[act[u]], Sa[u], ta[u], tb[u])
            pred = (flat + inc).reshape(Sa.shape)
            Sn, _, conv = self.newton(idx[act], pred, tb)
            step = self.state_norm(idx[act], pred - Sa)
            corr = self.state_norm(idx[act], Sn - pred)
            good = conv & (corr <= 0.5 * step + 1e-6 * self.scale[idx[act]])
            g, bad = act[good], act[~good]
            S[g] = Sn[good]
            moved = good & (np.abs(dlam) > 0)
            vel[act[moved]] = (Sn.reshape(len(act), -1)[moved] - flat[moved]) / dlam[moved, None]
            frac[g] = f1[good]
            h[g] = np.minimum(1.0, 2 * h[g])
            h[bad] /= 2
            ok[bad[h[bad] < 2.0 ** -MAX_HALVINGS]] = False

    def state_norm(self, idx, dS):
        """Max-norm of a state change, angles weighted by the length scale (mm)."""
        b = len(idx)
        planar = self.form.dof == 3
        pos = dS[..., :2] if planar else dS[..., :3]
        ang = dS[..., 2:] if planar else dS[..., 3:]
        return np.maximum(np.abs(pos).reshape(b, -1).max(1, initial=0),
                          self.scale[idx] * np.abs(ang).reshape(b, -1).max(1, initial=0))

    def check_residual(self, r):
        """(B, T) bool: a plan result that locked up or leaves a constraint row unmet."""
        return r.bad | ~(r.residual <= self.tol[:, None])

    def lockup_error(self, b, t, k, S, th):
        phase = float(t[max(k, 0)])
        p = self.p.take([b])
        C, _ = self.eval(p, S[None], th[None], jac=False, idx=[b])
        r = np.abs(C[0])
        if np.all(np.isfinite(r)) and r.max() > self.tol[b] and self.complete:
            worst = self.worst_rows(r)
            # a plan step could assemble yet another row fails: contradiction, not lock-up
            if not self._plan_bad(b, th):
                return OverConstrained(float(r.max()), worst, phase)
        detail = "before phase 0, moving from the drawn pose" if k < 0 else "cannot assemble"
        return LockUp(phase, detail)

    def _plan_bad(self, b, th):
        return bool(self.runner.run(self.p.take([b]), th[None, None], self.signs[[b]]).bad.any())

    def worst_rows(self, r) -> list[str]:
        labels = self.form.row_conn
        order = np.argsort(-r)
        out: list[str] = []
        for i in order:
            if r[i] <= 0 or len(out) >= 3:
                break
            if labels[i] not in out:
                out.append(labels[i])
        return out

    def diagnose_start(self, b, S, th):
        p = self.p.take([b])
        C, _ = self.eval(p, S[None], th[None], jac=False, idx=[b])
        r = np.abs(C[0])
        if not np.all(np.isfinite(r)):
            return LockUp(0.0, "the drawn pose cannot be assembled")
        if self.complete and self._plan_bad(b, th):
            return LockUp(0.0, "the drawn pose cannot be assembled")
        return OverConstrained(float(r.max()), self.worst_rows(r), None)

    def check_rank(self, S, th):
        """Raise UnderConstrained if the spatial Jacobian at S lacks full column rank."""
        sp = Spatial(self.model) if self.model.planar else self.form
        S6 = self.to_spatial(S, self.p.take([0]))
        base = None if self.base is None else self.base[:1]
        _, vals = sp.evaluate(self.p.take([0]), S6, th, base=base)
        J = dense(sp, vals)[0]
        # columns of fully fixed components are pinned by identity rows: drop them
        keep = np.flatnonzero(~np.isin(np.arange(sp.n) // 6, self.model.fixed_comps))
        J = J[:, keep]
        # rows that only touch fixed components are zero here; drop exact zero rows
        Jw = J[np.abs(J).max(1) > 0]
        if not Jw.size:
            return
        if self.model.planar:
            # block triangular: out-of-plane rows (z, axis) see only out-of-plane columns,
            # so full rank of both diagonal blocks proves full rank of J
            out_cols = np.isin(keep % 6, (2, 3, 4))
            out_rows = np.abs(Jw[:, ~out_cols]).max(1) == 0
            if _full_column_rank(Jw[~out_rows][:, ~out_cols]) and _full_column_rank(Jw[out_rows][:, out_cols]):
                return
        elif _full_column_rank(Jw):
            return
        s, V = _nullspace(Jw)
        if V.shape[1] == 0:
            return
        free = []
        for v in V.T:
            top = np.argsort(-np.abs(v))[:2]
            names = [self.model.dof_name(int(keep[i])) for i in top if abs(v[i]) > 0.2]
            free.append(" + ".join(names) if names else self.model.dof_name(int(keep[top[0]])))
        raise UnderConstrained(free)


def lstsq_step(J: np.ndarray, C: np.ndarray):
    """-J^+ C for a batch: J (b, m, n), C (b, m) or (b, m, k) -> (b, n) or (b, n, k).

    Columns are equilibrated, then a reduced QR solves the least-squares problem: unlike
    the normal equations J^T J this keeps the accuracy of cond(J), not cond(J)^2, which
    matters for bodies far from their frame origin. Redundant rows are fine (m >= n).
    Returns None where a triangular factor is singular (a dead point).
    """
    vec = C.ndim == 2
    rhs = C[..., None] if vec else C
    norm = np.sqrt(np.einsum("bmn,bmn->bn", J, J))
    norm = np.where(norm > 0, norm, 1.0)
    Js = J / norm[:, None, :]
    if J.shape[1] >= J.shape[2]:
        Q, R = np.linalg.qr(Js)
        try:
            x = np.linalg.solve(R, np.swapaxes(Q, 1, 2) @ rhs)
        except np.linalg.LinAlgError:
            return None
    else:  # fewer rows than unknowns: minimum-norm step
        try:
            x = np.swapaxes(Js, 1, 2) @ np.linalg.solve(Js @ np.swapaxes(Js, 1, 2), rhs)
        except np.linalg.LinAlgError:
            return None
    x = -x / norm[:, :, None]
    return x[..., 0] if vec else x


def _full_column_rank(J: np.ndarray) -> bool:
    """Pivoted QR rank test on an equilibrated matrix (m, n)."""
    import scipy.linalg

    if J.shape[1] == 0:
        return True
    if J.shape[0] < J.shape[1]:
        return False
    norm = np.linalg.norm(J, axis=0)
    if np.any(norm == 0):
        return False
    R = scipy.linalg.qr(J / norm, mode="r", pivoting=True)[0]
    d = np.abs(np.diag(R))
    return bool(d.min() > 1e-9 * d.max())


def _nullspace(J):
    """Singular values and an orthonormal basis (n, k) of the numerical null space of J."""
    norm = np.linalg.norm(J, axis=0)
    norm = np.where(norm > 0, norm, 1.0)
    _, s, Vt = np.linalg.svd(J / norm, full_matrices=True)
    n = J.shape[1]
    smax = s[0] if len(s) else 0.0
    rank = int(np.sum(s > 1e-9 * max(smax, 1e-300)))
    return s, Vt[rank:n].T


def _repeat(p: Params, T: int) -> Params:
    """Params with every member repeated T times (member-major), to evaluate B*T states."""
    return p.take(np.repeat(np.arange(p.batch), T))
