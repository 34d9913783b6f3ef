"""The compiled program of a closed-form plan: one numba loop over (member, phase).

``plan.build_plan`` orders the closed-form steps of a topology and flattens them into rows
of opcodes and indices (``Plan.ops``, ``Plan.topo``); ``run`` executes them for every
member and phase, takes the phase of every body placed from points, checks the planar
constraint rows the plan did not construct and writes states, markers and lock-up flags.
``cycle_angles`` builds the driver angles of a solve (drawn pose, path to phase 0, cycle).
Positions mm, angles rad; poses are complex numbers (``X + R z``).
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a core dependency; the same code runs uncompiled
    def njit(*args, **kwargs):
        return args[0] if args and callable(args[0]) else (lambda f: f)

# opcodes of the compiled program; one row of ``Plan.ops`` per geometric step
FIXED, ANGLE, FIXPOS, PIN_ALPHA, TWO, DYAD, RRP, RPR, PHASE = range(9)
NARGS = 10
NO_STATES = np.zeros((1, 1, 1, 3))  # ``init`` when the drawn pose is the start value
NO_TOL = np.zeros(0)  # ``tol`` when no member's first failure is wanted


@njit(cache=True, nogil=True)
def cycle_angles(t, off, ratio, drawn, path_step):
    """Driver angles (B, 1 + npath + T, ndrv) rad: the drawn pose, the path from it to phase 0, the cycle.

    ``t (T,)`` phases (revolutions), ``off, ratio (B, ndrv)`` driver offsets (rad) and
    ratios, ``drawn (B, ndrv)`` the drawn driver angles (rad). The path takes npath equal
    steps of at most ``path_step`` rad from the drawn angles to those of t[0]. Returns the
    angles, npath and whether t is ordered along the motion (increasing, steps of at most
    1/8 revolution), so phases taken from points can be unwrapped along it; npath is -1
    (and nothing else is computed) if some phase is not finite.
    """
    B, nd, T = off.shape[0], off.shape[1], t.shape[0]
    two_pi = 2.0 * np.pi
    for i in range(T):
        if not np.isfinite(t[i]):
            return np.empty((B, 0, nd)), -1, False
    far = 0.0
    for b in range(B):
        for d in range(nd):
            far = max(far, abs(off[b, d] + ratio[b, d] * two_pi * t[0] - drawn[b, d]))
    npath = int(np.ceil(far / path_step)) if B else 0
    th = np.empty((B, 1 + npath + T, nd))
    for b in range(B):
        for d in range(nd):
            w = ratio[b, d] * two_pi
            th[b, 0, d] = drawn[b, d]
            gap = off[b, d] + w * t[0] - drawn[b, d]
            for k in range(npath):
                th[b, 1 + k, d] = drawn[b, d] + ((k + 1.0) / npath) * gap
            for i in range(T):
                th[b, 1 + npath + i, d] = off[b, d] + w * t[i]
    ordered = True
    for i in range(T - 1):
        dt = t[i + 1] - t[i]
        if not (dt > 0 and dt <= 0.125):
            ordered = False
    return th, npath, ordered


@njit(cache=True, nogil=True)
def run(ops, kc, pin_a, pin_b, pol_a, pol_b, pol_chk, ph_a, ph_b, ph_chk, drv, drv_chk, fx_comp, fx_dim,
        fx_src, mk_point, placed, complete, points, state0, fx, ph_ratio, ph_off, pol_dir3, signs, tol, ang, theta,
        init, from_drawn, unwrap, residual, nmk, out, mk, bad, res, first):
    """The compiled program: every op for every (member b, phase t), then phases, rows, markers.

    Arguments: the plan's index arrays (``Plan.topo``), the members' arrays (``bind``),
    the phase angles ``ang`` (B, T, K) and driver angles ``theta`` (B, T, ndrv) rad, the
    start values and flags. Writes ``out`` (B, T, N, 3|6), ``mk`` (B, T, nmk, 3), ``bad``
    (B, T) and ``res`` (B, T) (max |C|, only with ``residual``). Start values: the drawn
    pose (``from_drawn``) or ``init`` (B, T or 1, N, 3). With ``tol`` (B,) given,
    ``first`` (B,) is the first t where member b is bad or (with ``residual``) its
    residual is not within tol[b], -1 where there is none; returns how many members
    have one (0 without ``tol``).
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
    prev = np.zeros(N)  # unwrapping: the previous phase relative to the drawn one, unwrapped
    Rprev = np.empty(N, np.complex128)  # and the rotation it was taken from
    z = np.empty(points.shape[1], np.complex128)
    rad = np.zeros((ops.shape[0], 2))  # link lengths r of the dyad steps
    inv = np.zeros((ops.shape[0], 2))  # and 1 / r^2
    pol_dir = np.empty(pol_dir3.shape[1], np.complex128)
    ti = init.shape[1]
    check = tol.shape[0] == B
    failed = 0
    for b in range(B):
        first[b] = -1
        for q in range(points.shape[1]):
            z[q] = points[b, q, 0] + 1j * points[b, q, 1]
        for q in range(pol_dir3.shape[1]):
            pol_dir[q] = pol_dir3[b, q, 0] + 1j * pol_dir3[b, q, 1]
        for c in range(N):
            e0[c] = np.cos(state0[b, c, 5]) - 1j * np.sin(state0[b, c, 5])
        for n in range(ops.shape[0]):  # link lengths of this member: constant over the cycle
            if ops[n, 0] == DYAD:
                rad[n, 0] = _norm(z[ops[n, 7]] - z[ops[n, 3]])
                rad[n, 1] = _norm(z[ops[n, 8]] - z[ops[n, 5]])
                inv[n, 0] = 1.0 / (rad[n, 0] * rad[n, 0])
                inv[n, 1] = 1.0 / (rad[n, 1] * rad[n, 1])
            elif ops[n, 0] == RRP:
                rad[n, 0] = _norm(z[ops[n, 4]] - z[ops[n, 2]])
                inv[n, 0] = 1.0 / (rad[n, 0] * rad[n, 0])
        for t in range(T):
            if t == 0 or (ti > 1 and not from_drawn):
                for c in range(N):
                    if from_drawn:
                        X0[c] = state0[b, c, 0] + 1j * state0[b, c, 1]
                        A0[c] = state0[b, c, 5]
                        R0[c] = np.conj(e0[c])
                    else:
                        X0[c] = init[b, t if ti > 1 else 0, c, 0] + 1j * init[b, t if ti > 1 else 0, c, 1]
                        A0[c] = init[b, t if ti > 1 else 0, c, 2]
                        R0[c] = np.cos(A0[c]) + 1j * np.sin(A0[c])
            if not complete:  # bodies the plan does not reach keep their start values
                X[:] = X0
                R[:] = R0
                A[:] = A0
            lock = False
            for n in range(ops.shape[0]):
                k = ops[n, 0]
                if k == FIXED:
                    if t == 0 or not complete:  # constant over the cycle; nothing overwrites it
                        c, i = ops[n, 1], ops[n, 2]
                        X[c] = fx[b, i, 0] + 1j * fx[b, i, 1]
                        A[c] = fx[b, i, 5]
                        R[c] = np.cos(A[c]) + 1j * np.sin(A[c])
                elif k == ANGLE:
                    c = ops[n, 1]
                    A[c] = ang[b, t, ops[n, 2]]
                    R[c] = np.cos(A[c]) + 1j * np.sin(A[c])
                elif k == PHASE:  # a gear pair: phase a = offset + ratio * phase b
                    c, j, src = ops[n, 1], ops[n, 2], ops[n, 3]
                    if ops[n, 4] == 1:  # b from a
                        A[c] = (A[src] - ph_off[b, j]) / ph_ratio[b, j]
                    else:
                        A[c] = ph_off[b, j] + ph_ratio[b, j] * A[src]
                    R[c] = np.cos(A[c]) + 1j * np.sin(A[c])
                elif k == FIXPOS:
                    c, i = ops[n, 1], ops[n, 2]
                    X[c] = fx[b, i, 0] + 1j * fx[b, i, 1]
                elif k == PIN_ALPHA:
                    c, x, y = ops[n, 1], ops[n, 2], ops[n, 3]
                    X[c] = X[kc[y]] + R[kc[y]] * z[y] - R[c] * z[x]
                elif k == TWO:
                    c, x1, y1, x2, y2 = ops[n, 1], ops[n, 2], ops[n, 3], ops[n, 4], ops[n, 5]
                    P1 = X[kc[y1]] + R[kc[y1]] * z[y1]
                    P2 = X[kc[y2]] + R[kc[y2]] * z[y2]
                    _place(X, R, c, z[x1], P1, z[x2], P2)
                elif k == DYAD:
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
                    _place_r(X, R, i, z[ai], PA, z[ci], PC, inv[n, 0])
                    _place_r(X, R, j, z[bj], PB, z[cj], PC, inv[n, 1])
                elif k == RRP:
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
                    _place_r(X, R, i, z[ai], PA, z[x], C, inv[n, 0])
                elif k == RPR:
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
            # phases of bodies placed from points, relative to the drawn phase: along ordered
            # samples, each step's turn is added to the last phase (continuous); otherwise
            # each lies within half a turn of the drawn phase
            for c in range(N):
                if placed[c]:
                    if unwrap and t > 0:
                        rel = prev[c] + _turn(R[c] * np.conj(Rprev[c]))
                    else:
                        q = R[c] * e0[c]
                        rel = np.arctan2(q.imag, q.real)
                    prev[c] = rel
                    Rprev[c] = R[c]
                    A[c] = state0[b, c, 5] + rel
            bad[b, t] = lock
            for c in range(N):
                out[b, t, c, 0] = X[c].real
                out[b, t, c, 1] = X[c].imag
                out[b, t, c, W - 1] = A[c]
                if W == 6:
                    out[b, t, c, 2] = state0[b, c, 2]
                    out[b, t, c, 3] = state0[b, c, 3]
                    out[b, t, c, 4] = state0[b, c, 4]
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
                if check and first[b] < 0 and (lock or not worst <= tol[b]):
                    first[b] = t
                    failed += 1
            elif check and first[b] < 0 and lock:
                first[b] = t
                failed += 1
            for q in range(nmk):
                u = mk_point[q]
                P = X[kc[u]] + R[kc[u]] * z[u]
                mk[b, t, q, 0] = P.real
                mk[b, t, q, 1] = P.imag
                mk[b, t, q, 2] = state0[b, kc[u], 2] + points[b, u, 2]
    return failed


@njit(cache=True)
def _turn(w):
    """The angle (rad) of a unit complex w, in (-pi, pi]; a small angle without atan2.

    With x = tan(angle / 2) = Im w / (1 + Re w), angle = 2 atan(x); for x^2 < 0.005 (angles
    under 8.1 deg) the atan series to x^15 is exact to rounding (next term < 1e-18 x).
    """
    c, s = w.real, w.imag
    if c > 0.0:
        x = s / (1.0 + c)
        y = x * x
        if y < 0.005:
            p = 1.0 / 15.0
            p = 1.0 / 13.0 - y * p
            p = 1.0 / 11.0 - y * p
            p = 1.0 / 9.0 - y * p
            p = 1.0 / 7.0 - y * p
            p = 1.0 / 5.0 - y * p
            p = 1.0 / 3.0 - y * p
            p = 1.0 - y * p
            return 2.0 * x * p
    return np.arctan2(s, c)


@njit(cache=True)
def _place(X, R, c, z1, P1, z2, P2):
    """Body c placed so its local points z1, z2 (complex) lie at world P1 and on P1->P2."""
    r = (P2 - P1) * np.conj(z2 - z1)
    r = r * (1.0 / np.sqrt(r.real * r.real + r.imag * r.imag))
    R[c] = r
    X[c] = P1 - r * z1


@njit(cache=True)
def _place_r(X, R, c, z1, P1, z2, P2, inv):
    """``_place`` where |z2 - z1| = |P2 - P1| = r is known (a dyad link), inv = 1 / r^2: no square root."""
    q = (P2 - P1) * np.conj(z2 - z1) * inv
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
