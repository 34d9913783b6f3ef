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
members and phases, then one compiled loop (numba) runs the geometric steps for every
(member, phase), takes the phase of every body placed from points, checks every
constraint row of the planar form and writes states and markers. Components the plan
cannot reach are left to Newton (``solver``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.design.model import Model, Params

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a core dependency; the same code runs uncompiled
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda f: f)

# opcodes of the compiled program; one row of ``Plan.ops`` per geometric step
_FIXED, _ANGLE, _FIXPOS, _PIN_ALPHA, _TWO, _DYAD, _RRP, _RPR = range(8)
_NARGS = 10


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
    ``angle_comps (K,)``: components whose phase the numpy phase stage gives (column k of
    the angle array); ``placed (N,) bool``: components whose phase is taken from points.
    """

    steps: list[Step]
    known: np.ndarray  # (N,) bool: pose known in closed form
    complete: bool
    ops: np.ndarray = None
    angle_comps: np.ndarray = None
    placed: np.ndarray = None
    profile: np.ndarray = None  # (nph,) bool: phase connections with a profile
    drivers_only: bool = False  # the phase stage is the drivers' angles, in driver order
    check_profile: np.ndarray = None  # profile phase rows the plan did not construct
    topo: tuple = ()  # the index arrays the compiled loop takes, contiguous int64


@dataclasses.dataclass
class PlanResult:
    """One run of the plan for B members at T driver settings: ``states (B, T, N, 3 or 6)``
    mm and rad; ``bad (B, T)``: a step could not close (lock-up) or was degenerate;
    ``residual (B, T)``: max |C| over the rows the plan did not construct, or None;
    ``markers (B, T, M, 3)`` mm, or None."""

    states: np.ndarray
    bad: np.ndarray
    residual: np.ndarray | None
    markers: np.ndarray | None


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
    _compile(m, plan, angle)
    return plan


def _distinct_pair(links):
    """The first two pins to known bodies at different points of the body, or None."""
    return next(((a, b) for i, a in enumerate(links) for b in links[i + 1:] if a[0] != b[0]), None)


def _compile(m: Model, plan: Plan, angle: np.ndarray) -> None:
    """Flatten the geometric steps into ``plan.ops``; note which phases come from angles."""
    col = {int(c): k for k, c in enumerate(np.flatnonzero(angle))}
    plan.angle_comps = np.flatnonzero(angle)
    placed = np.zeros(m.n_comp, bool)
    rows = []
    for n, st in enumerate(plan.steps):
        k, a = st.kind, st.args
        if k == "fixed":
            rows.append((_FIXED, st.comps[0], a[0]))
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
    phase_steps = [st for st in plan.steps if st.kind in ("fixed", "alpha_driver", "alpha_phase")]
    plan.drivers_only = len(phase_steps) == len(m.drv_comp) and all(
        st.kind == "alpha_driver" and st.args[0] == n and st.comps[0] == plan.angle_comps[n]
        for n, st in enumerate(phase_steps))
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

    def run(self, p: Params, theta: np.ndarray, signs: np.ndarray, S: np.ndarray | None = None,
            spatial: bool = False, unwrap: bool = False, residual: bool = False,
            markers: bool = False) -> PlanResult:
        """Poses of every member at driver angles theta (B, T, ndrv) rad.

        ``signs (B, nsteps)`` from ``branch_signs``. ``spatial``: states (B, T, N, 6), z,
        gamma, beta from the drawn pose; else (B, T, N, 3). ``unwrap``: the T samples are
        consecutive along the motion (less than half a turn apart), so phases taken from
        points are made continuous along T; otherwise each lies within half a turn of the
        drawn phase. Components the plan does not reach keep the values in ``S``
        (B, T or 1, N, 3) (or the drawn pose). ``residual``: also max |C| over the planar
        rows at every (member, phase); ``markers``: also the marker positions (mm).
        """
        m = self.model
        B, T = theta.shape[:2]
        out = np.empty((B, T, m.n_comp, 6 if spatial else 3))
        nmk = len(m.marker_point) if markers else 0
        mk = np.empty((B, T, nmk, 3))
        bad = np.empty((B, T), bool)
        res = np.empty((B, T))
        c = np.ascontiguousarray
        init = _NO_STATES if S is None else c(S, float)
        _run(*self.plan.topo, c(p.points, float), c(p.state0, float), c(p.fx_state, float),
             self.angles(p, theta), c(p.ph_ratio, float), c(p.ph_offset, float), c(p.pol_dir, float),
             c(theta, float), c(signs, float), init, S is None, bool(unwrap), bool(residual), nmk,
             out, mk, bad, res)
        if residual and len(self.plan.check_profile):
            A = out[..., -1]
            for k in self.plan.check_profile:
                f = np.asarray(m.ph_profile[k](A[..., m.ph_b[k]])[0], float)
                res = np.maximum(res, np.abs(A[..., m.ph_a[k]] - p.ph_offset[:, k, None] - f))
        return PlanResult(out, bad, res if residual else None, mk if markers else None)


_NO_STATES = np.zeros((1, 1, 1, 3))


@njit(cache=True, nogil=True)
def _run(ops, kc, pin_a, pin_b, pol_a, pol_b, pol_chk, ph_a, ph_b, ph_chk, drv, drv_chk, fx_comp, fx_dim,
         fx_src, mk_point, placed, complete, points, state0, fx, ang, ph_ratio, ph_off, pol_dir3, theta, signs, init,
         from_drawn, unwrap, residual, nmk, out, mk, bad, res):
    """The compiled program: every op for every (member b, phase t), then phases, rows, markers.

    Writes ``out`` (B, T, N, 3|6), ``mk`` (B, T, nmk, 3), ``bad`` (B, T) and ``res`` (B, T)
    (max |C|, only with ``residual``). Start values: the drawn pose (``from_drawn``) or
    ``init`` (B, T or 1, N, 3).
    """
    B, T, N = out.shape[0], out.shape[1], out.shape[2]
    W = out.shape[3]
    X = np.empty(N, np.complex128)  # positions x + iy
    R = np.empty(N, np.complex128)  # rotations e^{i alpha}
    A = np.empty(N)
    X0 = np.empty(N, np.complex128)
    R0 = np.empty(N, np.complex128)
    A0 = np.empty(N)
    e0 = np.empty(N, np.complex128)  # e^{-i alpha_drawn}
    prev = np.zeros(N)  # unwrapping: previous relative phase and the turns added so far
    turns = np.zeros(N)
    z = np.empty(points.shape[1], np.complex128)
    rad = np.zeros((ops.shape[0], 2))
    pol_dir = np.empty(pol_dir3.shape[1], np.complex128)
    ti = init.shape[1]
    two_pi = 2.0 * np.pi
    for b in range(B):
        for q in range(points.shape[1]):
            z[q] = points[b, q, 0] + 1j * points[b, q, 1]
        for q in range(pol_dir3.shape[1]):
            pol_dir[q] = pol_dir3[b, q, 0] + 1j * pol_dir3[b, q, 1]
        for c in range(N):
            e0[c] = np.cos(state0[b, c, 5]) - 1j * np.sin(state0[b, c, 5])
        for n in range(ops.shape[0]):  # link lengths of this member: constant over the cycle
            if ops[n, 0] == _DYAD:
                rad[n, 0] = _norm(z[ops[n, 7]] - z[ops[n, 3]])
                rad[n, 1] = _norm(z[ops[n, 8]] - z[ops[n, 5]])
            elif ops[n, 0] == _RRP:
                rad[n, 0] = _norm(z[ops[n, 4]] - z[ops[n, 2]])
        for t in range(T):
            if t == 0 or (ti > 1 and not from_drawn):
                for c in range(N):
                    if from_drawn:
                        X0[c] = state0[b, c, 0] + 1j * state0[b, c, 1]
                        A0[c] = state0[b, c, 5]
                        R0[c] = np.conj(e0[c])
                    else:
                        s = init[b, t if ti > 1 else 0, c]
                        X0[c] = s[0] + 1j * s[1]
                        A0[c] = s[2]
                        R0[c] = np.cos(s[2]) + 1j * np.sin(s[2])
            if not complete:  # bodies the plan does not reach keep their start values
                X[:] = X0
                R[:] = R0
                A[:] = A0
            lock = False
            for n in range(ops.shape[0]):
                k = ops[n, 0]
                if k == _FIXED:
                    if t == 0 or not complete:  # constant over the cycle; nothing overwrites it
                        c, i = ops[n, 1], ops[n, 2]
                        X[c] = fx[b, i, 0] + 1j * fx[b, i, 1]
                        A[c] = fx[b, i, 5]
                        R[c] = np.cos(A[c]) + 1j * np.sin(A[c])
                elif k == _ANGLE:
                    c = ops[n, 1]
                    A[c] = ang[b, t, ops[n, 2]]
                    R[c] = np.cos(A[c]) + 1j * np.sin(A[c])
                elif k == _FIXPOS:
                    c, i = ops[n, 1], ops[n, 2]
                    X[c] = fx[b, i, 0] + 1j * fx[b, i, 1]
                elif k == _PIN_ALPHA:
                    c, x, y = ops[n, 1], ops[n, 2], ops[n, 3]
                    X[c] = X[kc[y]] + R[kc[y]] * z[y] - R[c] * z[x]
                elif k == _TWO:
                    c, x1, y1, x2, y2 = ops[n, 1], ops[n, 2], ops[n, 3], ops[n, 4], ops[n, 5]
                    P1 = X[kc[y1]] + R[kc[y1]] * z[y1]
                    P2 = X[kc[y2]] + R[kc[y2]] * z[y2]
                    _place(X, R, c, z[x1], P1, z[x2], P2)
                elif k == _DYAD:
                    i, j, ai, pa, bj, pb, ci, cj = ops[n, 1], ops[n, 2], ops[n, 3], ops[n, 4], ops[n, 5], ops[n, 6], ops[n, 7], ops[n, 8]
                    PA = X[kc[pa]] + R[kc[pa]] * z[pa]
                    PB = X[kc[pb]] + R[kc[pb]] * z[pb]
                    r1, r2 = rad[n, 0], rad[n, 1]
                    dv = PB - PA
                    d2 = dv.real * dv.real + dv.imag * dv.imag
                    d = np.sqrt(d2)
                    dd = d if d > 0 else 1.0
                    a = (r1 * r1 - r2 * r2 + d2) / (2 * dd)
                    h2 = r1 * r1 - a * a
                    if h2 < 0 or d <= 0:
                        lock = True
                    h = np.sqrt(h2) if h2 > 0 else 0.0
                    PC = PA + dv * ((a + 1j * signs[b, ops[n, 9]] * h) * (1.0 / dd))
                    _place_r(X, R, i, z[ai], PA, z[ci], PC, r1)
                    _place_r(X, R, j, z[bj], PB, z[cj], PC, r2)
                elif k == _RRP:
                    i, ai, pa, x, kk = ops[n, 1], ops[n, 2], ops[n, 3], ops[n, 4], ops[n, 5]
                    PA = X[kc[pa]] + R[kc[pa]] * z[pa]
                    lb = pol_b[kk]
                    L = X[kc[lb]] + R[kc[lb]] * z[lb]
                    D = R[kc[lb]] * pol_dir[kk]
                    r0 = rad[n, 0]
                    w = L - PA
                    bb = (D * np.conj(w)).real
                    disc = bb * bb - (w.real * w.real + w.imag * w.imag - r0 * r0)
                    if disc < 0:
                        lock = True
                    u = -bb + signs[b, ops[n, 6]] * np.sqrt(disc if disc > 0 else 0.0)
                    C = L + u * D
                    _place_r(X, R, i, z[ai], PA, z[x], C, r0)
                elif k == _RPR:
                    # R (conj(d) (Q - P)) has imaginary part e = Im(conj(d) (zL - zx)): the
                    # line of i (base zL, direction d, local) passes through Q
                    i, x, y, pa, kk = ops[n, 1], ops[n, 2], ops[n, 3], ops[n, 4], ops[n, 5]
                    P = X[kc[y]] + R[kc[y]] * z[y]
                    Q = X[kc[pa]] + R[kc[pa]] * z[pa]
                    d = pol_dir[kk]
                    w = np.conj(d) * (Q - P)
                    aw = _norm(w)
                    e = (np.conj(d) * (z[pol_b[kk]] - z[x])).imag
                    sg = e / aw if aw > 0 else 2.0
                    if not abs(sg) <= 1.0:
                        lock = True
                        sg = 0.0
                    q = (w * (1.0 / aw)) * (signs[b, ops[n, 6]] * np.sqrt(1.0 - sg * sg) - 1j * sg)
                    R[i] = q
                    X[i] = P - q * z[x]
            for c in range(N):  # a degenerate step (coincident points) leaves NaN: a failure too
                nan = X[c].real + X[c].imag + R[c].real + R[c].imag
                if nan != nan:
                    lock = True
            # phases of bodies placed from points: relative to the drawn phase, unwrapped
            for c in range(N):
                if placed[c]:
                    q = R[c] * e0[c]
                    rel = np.arctan2(q.imag, q.real)
                    if unwrap:
                        if t == 0:
                            turns[c] = 0.0
                        elif rel - prev[c] > np.pi:  # both in (-pi, pi]: at most one turn apart
                            turns[c] -= two_pi
                        elif rel - prev[c] < -np.pi:
                            turns[c] += two_pi
                        prev[c] = rel
                        rel += turns[c]
                    A[c] = state0[b, c, 5] + rel
            bad[b, t] = lock
            o = out[b, t]
            for c in range(N):
                o[c, 0] = X[c].real
                o[c, 1] = X[c].imag
                o[c, W - 1] = A[c]
                if W == 6:
                    o[c, 2] = state0[b, c, 2]
                    o[c, 3] = state0[b, c, 3]
                    o[c, 4] = state0[b, c, 4]
            if residual:
                worst = 0.0
                for q in range(pin_a.shape[0]):
                    u, v = pin_a[q], pin_b[q]
                    e = X[kc[u]] + R[kc[u]] * z[u] - X[kc[v]] - R[kc[v]] * z[v]
                    worst = _worse(_worse(worst, abs(e.real)), abs(e.imag))
                for i in range(pol_chk.shape[0]):
                    q = pol_chk[i]
                    u, v = pol_a[q], pol_b[q]
                    D = R[kc[v]] * pol_dir[q]
                    w = X[kc[u]] + R[kc[u]] * z[u] - X[kc[v]] - R[kc[v]] * z[v]
                    worst = _worse(worst, abs((np.conj(D) * w).imag))
                for i in range(ph_chk.shape[0]):
                    q = ph_chk[i]
                    worst = _worse(worst, abs(A[ph_a[q]] - ph_off[b, q] - ph_ratio[b, q] * A[ph_b[q]]))
                for q in range(fx_comp.shape[0]):
                    c, dm = fx_comp[q], fx_dim[q]
                    val = X[c].real if dm == 0 else (X[c].imag if dm == 1 else A[c])
                    worst = _worse(worst, abs(val - fx[b, fx_src[q] // 6, fx_src[q] % 6]))
                for i in range(drv_chk.shape[0]):
                    q = drv_chk[i]
                    worst = _worse(worst, abs(A[drv[q]] - theta[b, t, q]))
                res[b, t] = worst
            for q in range(nmk):
                u = mk_point[q]
                P = X[kc[u]] + R[kc[u]] * z[u]
                mk[b, t, q, 0] = P.real
                mk[b, t, q, 1] = P.imag
                mk[b, t, q, 2] = state0[b, kc[u], 2] + points[b, u, 2]


@njit(cache=True)
def _place(X, R, c, z1, P1, z2, P2):
    """Body c placed so its local points z1, z2 (complex) lie at world P1 and on P1->P2."""
    r = (P2 - P1) * np.conj(z2 - z1)
    r = r * (1.0 / np.sqrt(r.real * r.real + r.imag * r.imag))
    R[c] = r
    X[c] = P1 - r * z1


@njit(cache=True)
def _place_r(X, R, c, z1, P1, z2, P2, r):
    """``_place`` where |z2 - z1| = |P2 - P1| = r is known (a dyad link): no square root."""
    q = (P2 - P1) * np.conj(z2 - z1) * (1.0 / (r * r))
    R[c] = q
    X[c] = P1 - q * z1


@njit(cache=True)
def _norm(q):
    return np.sqrt(q.real * q.real + q.imag * q.imag)


@njit(cache=True)
def _worse(worst, e):
    """The larger of two residuals; a NaN residual is infinitely bad."""
    if e != e:
        return np.inf
    return e if e > worst else worst


def _rot(v, ang):
    """Rotate 2-vectors v (..., 2) by angles ang (...)."""
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _drawn(m: Model, p: Params, S0, idx):
    c = m.point_comp[idx]
    return S0[:, c, :2] + _rot(p.points[:, idx, :2], S0[:, c, 2])
