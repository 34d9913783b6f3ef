"""A compiled solve plan for planar assemblies: closed-form steps in dependency order.

Where the topology allows it, each component's pose follows in closed form from poses
already known: the input driver and gears fix phases, a known phase plus a pin to a known
point fixes a body, two pins to known points fix a body, an RRR dyad is a circle-circle
intersection, an RRP dyad a circle-line intersection, and a body pinned to a known point
whose line passes through a known point (a link sliding through a swivel) follows from one
arcsine. The assembly branch of every
dyad (the sign of the square root) is read off the drawn pose and kept for the whole
cycle, so the mechanism cannot jump branch; a negative discriminant is a lock-up.

The plan is built once per topology (``build_plan``) and compiled into a flat program:
the phase steps (drivers, gears, fixed bodies) are evaluated with numpy over all
members and phases (or are the driver angles themselves), then one compiled loop
(numba, ``plan_program``) runs the geometric steps for every (member, phase), takes the
phase of every body placed from points, checks every constraint row of the planar form
and writes states and markers. Components the plan cannot reach are left to Newton
(``solver``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.design.model import Model, Params

from mechhw.design import plan_program
from mechhw.design.plan_program import ANGLE as _ANGLE, DYAD as _DYAD, FIXED as _FIXED, FIXPOS as _FIXPOS
from mechhw.design.plan_program import NARGS as _NARGS, PHASE as _PHASE, PIN_ALPHA as _PIN_ALPHA, RPR as _RPR
from mechhw.design.plan_program import RRP as _RRP, TWO as _TWO


@dataclasses.dataclass
class Step:
    """One closed-form step: its kind, the components it makes known, its point indices."""

    kind: str
    comps: tuple
    args: tuple


@dataclasses.dataclass
class Plan:
    """Closed-form steps of one topology and their compiled form.

    ``ops (n, 10) int64``: one row per geometric step (opcode, then its indices);
    ``angle_comps (K,)``: components other than fixed bodies whose phase the numpy phase
    stage gives (column k of the angle array); ``placed (N,) bool``: components whose
    phase is taken from points.
    """

    steps: list[Step]
    known: np.ndarray  # (N,) bool: pose known in closed form
    complete: bool
    ops: np.ndarray = None
    angle_comps: np.ndarray = None
    placed: np.ndarray = None
    profile: np.ndarray = None  # (nph,) bool: phase connections with a profile
    drivers_only: bool = False  # the angle array is the driver angles (no profiled gear)
    check_profile: np.ndarray = None  # profile phase rows the plan did not construct
    topo: tuple = ()  # the index arrays the compiled loop takes, contiguous int64


@dataclasses.dataclass
class PlanResult:
    """One run of the plan for B members at T driver settings: ``states (B, T, N, 3 or 6)``
    mm and rad; ``bad (B, T)``: a step could not close (lock-up) or was degenerate;
    ``residual (B, T)``: max |C| over the rows the plan did not construct, or None;
    ``markers (B, T, M, 3)`` mm, or None; ``first (B,)`` int, with a tolerance: the first
    t where a member is bad or its residual exceeds its tolerance, -1 if none, else None;
    ``failed``: how many members have one."""

    states: np.ndarray
    bad: np.ndarray
    residual: np.ndarray | None
    markers: np.ndarray | None
    first: np.ndarray | None = None
    failed: int = 0


def build_plan(model: Model) -> Plan:
    """Order closed-form steps for a planar model (topology only) and compile them."""
    m = model
    N = m.n_comp
    kc = m.point_comp
    pose = np.zeros(N, bool)
    alpha = np.zeros(N, bool)  # phase known (as an angle or from points)
    angle = np.zeros(N, bool)  # phase known as an angle, before any geometry
    fixed_pos = np.zeros(N, bool)
    steps: list[Step] = []
    for i, (c, free) in enumerate(zip(m.fx_comp, m.fx_free_phase)):
        if free:
            fixed_pos[c] = True
        elif not pose[c]:
            pose[c] = alpha[c] = angle[c] = True
            steps.append(Step("fixed", (int(c),), (i,)))
    fixed_pos_idx = {int(c): i for i, (c, free) in enumerate(zip(m.fx_comp, m.fx_free_phase)) if free}
    pins = [(int(a), int(b)) for a, b in zip(m.pin_a, m.pin_b)]

    def pins_to_known(c):
        """(point on c, point on a known comp) for every pin from c to a known body."""
        out = []
        for a, b in pins:
            if kc[a] == c and pose[kc[b]]:
                out.append((a, b))
            elif kc[b] == c and pose[kc[a]]:
                out.append((b, a))
        return out

    progress = True
    while progress:
        progress = False
        for d, c in enumerate(m.drv_comp):
            if not alpha[c]:
                alpha[c] = angle[c] = True
                steps.append(Step("alpha_driver", (int(c),), (d,)))
                progress = True
        # gears follow phases known as angles only, so the whole phase stage runs first
        for k, (a, b) in enumerate(zip(m.ph_a, m.ph_b)):
            if angle[b] and not alpha[a]:
                alpha[a] = angle[a] = True
                steps.append(Step("alpha_phase", (int(a),), (k, False)))
                progress = True
            elif angle[a] and not alpha[b] and m.ph_profile[k] is None:
                alpha[b] = angle[b] = True
                steps.append(Step("alpha_phase", (int(b),), (k, True)))
                progress = True
        for c in range(N):
            if pose[c]:
                continue
            if alpha[c]:
                if c in fixed_pos_idx:
                    steps.append(Step("pose_fixedpos", (c,), (fixed_pos_idx[c],)))
                    pose[c] = progress = True
                    continue
                links = pins_to_known(c)
                if links:
                    steps.append(Step("pose_pin_alpha", (c,), links[0]))
                    pose[c] = progress = True
                    continue
            links = pins_to_known(c)
            distinct = _distinct_pair(links)
            if distinct is not None:
                (a1, b1), (a2, b2) = distinct
                steps.append(Step("pose_two", (c,), (a1, b1, a2, b2)))
                pose[c] = alpha[c] = progress = True
        # RRR dyads: unknown i, j pinned together, each pinned to a known body elsewhere
        for a, b in pins:
            i, j = int(kc[a]), int(kc[b])
            if pose[i] or pose[j] or alpha[i] or alpha[j]:
                continue
            li = [(x, y) for x, y in pins_to_known(i) if x != a]
            lj = [(x, y) for x, y in pins_to_known(j) if x != b]
            if li and lj:
                steps.append(Step("dyad", (i, j), (li[0][0], li[0][1], lj[0][0], lj[0][1], a, b)))
                pose[i] = pose[j] = alpha[i] = alpha[j] = progress = True
        # RRP dyads: unknown i pinned to a known body, a point of i on a line of a known body
        for k, (pa, pb) in enumerate(zip(m.pol_a, m.pol_b)):
            i = int(kc[pa])
            if pose[i] or alpha[i] or not pose[kc[pb]]:
                continue
            li = [(x, y) for x, y in pins_to_known(i) if x != pa]
            if li:
                steps.append(Step("rrp", (i,), (li[0][0], li[0][1], int(pa), k)))
                pose[i] = alpha[i] = progress = True
        # RPR: unknown i pinned to a known body, its line through a point of a known body
        # (a link sliding through a swivel)
        for k, (pa, pb) in enumerate(zip(m.pol_a, m.pol_b)):
            i = int(kc[pb])
            if pose[i] or alpha[i] or not pose[kc[pa]]:
                continue
            li = pins_to_known(i)
            if li:
                steps.append(Step("rpr", (i,), (li[0][0], li[0][1], int(pa), k)))
                pose[i] = alpha[i] = progress = True
    plan = Plan(steps, pose.copy(), bool(pose.all()))
    _compile(m, plan)
    return plan


def _distinct_pair(links):
    """The first two pins to known bodies at different points of the body, or None."""
    return next(((a, b) for i, a in enumerate(links) for b in links[i + 1:] if a[0] != b[0]), None)


def _compile(m: Model, plan: Plan) -> None:
    """Flatten the geometric steps into ``plan.ops``; note which phases come from angles."""
    # fixed bodies take their phase from their own row (_FIXED), not from the angle array;
    # without profiled (non-circular) gears the compiled loop takes every gear phase from
    # the driver angles itself (_PHASE), and the angle array is the driver angles
    angle_steps = [st for st in plan.steps if st.kind in ("alpha_driver", "alpha_phase")]
    plan.drivers_only = not any(st.kind == "alpha_phase" and m.ph_profile[st.args[0]] is not None
                                for st in angle_steps)
    if plan.drivers_only:
        plan.angle_comps = np.asarray(m.drv_comp, np.int64)
        col = {}
    else:
        plan.angle_comps = np.array([st.comps[0] for st in angle_steps], np.int64)
        col = {int(c): k for k, c in enumerate(plan.angle_comps)}
    placed = np.zeros(m.n_comp, bool)
    rows = []
    for n, st in enumerate(plan.steps):
        k, a = st.kind, st.args
        if k == "fixed":
            rows.append((_FIXED, st.comps[0], a[0]))
        elif k == "alpha_driver" and plan.drivers_only:
            rows.append((_ANGLE, st.comps[0], a[0]))
        elif k == "alpha_phase" and plan.drivers_only:
            j, inverse = a
            src = int(m.ph_a[j]) if inverse else int(m.ph_b[j])
            rows.append((_PHASE, st.comps[0], j, src, int(bool(inverse))))
        elif k in ("alpha_driver", "alpha_phase"):
            rows.append((_ANGLE, st.comps[0], col[st.comps[0]]))
        elif k == "pose_fixedpos":
            rows.append((_FIXPOS, st.comps[0], a[0]))
        elif k == "pose_pin_alpha":
            rows.append((_PIN_ALPHA, st.comps[0], a[0], a[1]))
        elif k == "pose_two":
            rows.append((_TWO, st.comps[0]) + tuple(a))
            placed[st.comps[0]] = True
        elif k == "dyad":
            rows.append((_DYAD,) + tuple(st.comps) + tuple(a) + (n,))
            placed[list(st.comps)] = True
        elif k == "rrp":
            rows.append((_RRP, st.comps[0]) + tuple(a) + (n,))
            placed[st.comps[0]] = True
        elif k == "rpr":
            rows.append((_RPR, st.comps[0]) + tuple(a) + (n,))
            placed[st.comps[0]] = True
    ops = np.full((len(rows), _NARGS), -1, np.int64)
    for r, row in enumerate(rows):
        ops[r, : len(row)] = row
    plan.ops, plan.placed = ops, placed
    plan.profile = np.array([f is not None for f in m.ph_profile], bool)
    # rows that hold by construction (the plan placed a body on them) need no check; the
    # others (redundant pins, the second pin of a body placed from two points, ...) do
    pin_of = {}
    for k, (a, b) in enumerate(zip(m.pin_a, m.pin_b)):
        pin_of.setdefault(frozenset((int(a), int(b))), []).append(k)
    made_pins, made_pols, made_ph, made_drv, made_fx = set(), set(), set(), set(), {}

    def made(x, y):
        ks = [k for k in pin_of.get(frozenset((int(x), int(y))), []) if k not in made_pins]
        if ks:
            made_pins.add(ks[0])

    for st in plan.steps:
        k, a = st.kind, st.args
        if k == "fixed":
            made_fx[a[0]] = (0, 1, 2)
        elif k == "pose_fixedpos":
            made_fx[a[0]] = (0, 1)
        elif k == "alpha_driver":
            made_drv.add(a[0])
        elif k == "alpha_phase":
            made_ph.add(a[0])
        elif k == "pose_pin_alpha":
            made(a[0], a[1])
        elif k == "pose_two":
            made(a[0], a[1])
        elif k == "dyad":
            made(a[0], a[1]), made(a[2], a[3]), made(a[4], a[5])
        elif k in ("rrp", "rpr"):
            made(a[0], a[1])
            made_pols.add(a[3])
    fx_dims = [(0, 1) if free else (0, 1, 2) for free in m.fx_free_phase]
    fx_rows = [(i, x) for i, d in enumerate(fx_dims) for x in d if x not in made_fx.get(i, ())]
    pins = [k for k in range(len(m.pin_a)) if k not in made_pins]
    plan.check_profile = np.array([k for k in range(len(m.ph_a)) if plan.profile[k] and k not in made_ph], np.int64)
    i64 = lambda xs: np.ascontiguousarray(xs, np.int64)  # noqa: E731
    plan.topo = (
        i64(ops), i64(m.point_comp), i64(m.pin_a[pins]), i64(m.pin_b[pins]), i64(m.pol_a), i64(m.pol_b),
        i64([k for k in range(len(m.pol_a)) if k not in made_pols]), i64(m.ph_a), i64(m.ph_b),
        i64([k for k in range(len(m.ph_a)) if not plan.profile[k] and k not in made_ph]), i64(m.drv_comp),
        i64([d for d in range(len(m.drv_comp)) if d not in made_drv]), i64([m.fx_comp[i] for i, _ in fx_rows]),
        i64([x for _, x in fx_rows]), i64([6 * i + (5 if x == 2 else x) for i, x in fx_rows]),
        i64(m.marker_point), placed, bool(plan.complete))


class PlanRunner:
    """Evaluates a plan for B parameter sets at T driver settings at once."""

    def __init__(self, model: Model, plan: Plan):
        self.model, self.plan = model, plan

    def branch_signs(self, p: Params) -> np.ndarray:
        """(B, nsteps): the sign of every dyad step's drawn-pose assembly branch (0 elsewhere)."""
        m = self.model
        S0 = p.state0[..., [0, 1, 5]]
        signs = np.zeros((p.batch, len(self.plan.steps)))
        for n, st in enumerate(self.plan.steps):
            if st.kind == "dyad":
                ai, A, bj, Bp, ci, _ = st.args
                PA, PB, PC = (_drawn(m, p, S0, x) for x in (A, Bp, ci))
                cr = _cross(PB - PA, PC - PA)
                signs[:, n] = np.where(cr >= 0, 1.0, -1.0)
            elif st.kind == "rrp":
                ai, A, x, k = st.args
                PA, PX = _drawn(m, p, S0, A), _drawn(m, p, S0, x)
                L = _drawn(m, p, S0, m.pol_b[k])
                D = _rot(p.pol_dir[:, k, :2], S0[:, m.point_comp[m.pol_b[k]], 2])
                # C = L + u D with |C - A| = r: the drawn u relative to the midpoint -b
                b = np.sum(D * (L - PA), -1)
                u = np.sum(D * (PX - L), -1)
                signs[:, n] = np.where(u + b >= 0, 1.0, -1.0)
            elif st.kind == "rpr":
                x, y, pa, k = st.args
                i = st.comps[0]
                # the line's direction against the swivel seen from the pin: along (+1) or back (-1)
                D = _rot(p.pol_dir[:, k, :2], S0[:, i, 2])
                w = _drawn(m, p, S0, pa) - _drawn(m, p, S0, y)
                signs[:, n] = np.where(np.sum(D * w, -1) >= 0, 1.0, -1.0)
        return signs

    def angles(self, p: Params, theta: np.ndarray) -> np.ndarray:
        """Phases (B, T, K) rad of ``plan.angle_comps`` at driver angles theta (B, T, ndrv)."""
        if self.plan.drivers_only:
            return np.ascontiguousarray(theta, float)  # the drivers' own angles, in driver order
        m = self.model
        B, T = theta.shape[:2]
        known: dict[int, np.ndarray] = {}
        for st in self.plan.steps:
            k = st.kind
            if k == "fixed":
                known[st.comps[0]] = p.fx_state[:, st.args[0], 5][:, None]
            elif k == "alpha_driver":
                known[st.comps[0]] = theta[..., st.args[0]]
            elif k == "alpha_phase":
                j, inverse = st.args
                a, b = int(m.ph_a[j]), int(m.ph_b[j])
                r, off = p.ph_ratio[:, j, None], p.ph_offset[:, j, None]
                if inverse:
                    known[b] = (known[a] - off) / r
                elif m.ph_profile[j] is not None:
                    known[a] = off + np.asarray(m.ph_profile[j](known[b])[0], float)
                else:
                    known[a] = off + r * known[b]
        comps = self.plan.angle_comps
        out = np.empty((B, T, len(comps)))
        for k, c in enumerate(comps):
            out[..., k] = known[int(c)]
        return out

    def bind(self, p: Params, signs: np.ndarray, tol: np.ndarray | None = None) -> tuple:
        """The compiled program's fixed arguments for members ``p`` with branch ``signs``
        (B, nsteps) and tolerances ``tol`` (B,) mm or None: reusable over many ``run`` calls."""
        c = np.ascontiguousarray
        return self.plan.topo + (c(p.points, float), c(p.state0, float), c(p.fx_state, float),
                                 c(p.ph_ratio, float), c(p.ph_offset, float), c(p.pol_dir, float), c(signs, float),
                                 plan_program.NO_TOL if tol is None else c(tol, float))

    def run(self, p: Params, theta: np.ndarray, signs: np.ndarray, S: np.ndarray | None = None,
            spatial: bool = False, unwrap: bool = False, residual: bool = False,
            markers: bool = False, tol: np.ndarray | None = None, bound: tuple | None = None) -> PlanResult:
        """Poses of every member at driver angles theta (B, T, ndrv) rad.

        ``signs (B, nsteps)`` from ``branch_signs``. ``spatial``: states (B, T, N, 6), z,
        gamma, beta from the drawn pose; else (B, T, N, 3). ``unwrap``: the T samples are
        consecutive along the motion (less than half a turn apart), so phases taken from
        points are made continuous along T; otherwise each lies within half a turn of the
        drawn phase. Components the plan does not reach keep the values in ``S``
        (B, T or 1, N, 3) (or the drawn pose). ``residual``: also max |C| over the planar
        rows at every (member, phase); ``markers``: also the marker positions (mm); ``tol``
        (B,) mm: also each member's first failing t (``first``). ``bound``: ``bind(p, signs,
        tol)`` made earlier (then signs and tol are not read again).
        """
        m = self.model
        B, T = theta.shape[:2]
        out = np.empty((B, T, m.n_comp, 6 if spatial else 3))
        nmk = len(m.marker_point) if markers else 0
        mk = np.empty((B, T, nmk, 3))
        bad = np.empty((B, T), bool)
        res = np.empty((B, T))
        first = np.empty(B, np.int64)
        bound = self.bind(p, signs, tol) if bound is None else bound
        c = np.ascontiguousarray
        init = plan_program.NO_STATES if S is None else c(S, float)
        theta = c(theta, float)
        failed = plan_program.run(*bound, self.angles(p, theta), theta, init, S is None, bool(unwrap),
                                  bool(residual), nmk, out, mk, bad, res, first)
        chk = bound[-1]
        if residual and len(self.plan.check_profile):
            A = out[..., -1]
            for k in self.plan.check_profile:
                f = np.asarray(m.ph_profile[k](A[..., m.ph_b[k]])[0], float)
                res = np.maximum(res, np.abs(A[..., m.ph_a[k]] - p.ph_offset[:, k, None] - f))
            if len(chk):  # the profile rows may fail earlier than the compiled rows did
                fail = bad | ~(res <= chk[:, None])
                first = np.where(fail.any(1), np.argmax(fail, 1), -1)
                failed = int((first >= 0).sum())
        return PlanResult(out, bad, res if residual else None, mk if markers else None,
                          first if len(chk) else None, failed)


def _rot(v, ang):
    """Rotate 2-vectors v (..., 2) by angles ang (...)."""
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _drawn(m: Model, p: Params, S0, idx):
    c = m.point_comp[idx]
    return S0[:, c, :2] + _rot(p.points[:, idx, :2], S0[:, c, 2])
