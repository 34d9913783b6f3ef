"""Gear trains that connect placed gears to one input driver (paper Sec. 6.1, Problem 9).

Gears are given with a centre (x, y, z) in mm, the z axis as their common axis direction,
and a required angular velocity omega (revolutions per input revolution, an exact
Fraction, signed about +z); their radius may be fixed or free with a target. The user
names pairs to connect, one step at a time; gears of earlier steps are held fixed:

* same axis: a parallel connection (one shaft; equal omega; at least a face width apart);
* same plane: a sequential connection, with n in-between idlers, n odd when the two turn
  the same way and even otherwise, grown by two while the chain cannot span the distance;
* neither: combined, a new gear on the first gear's shaft in the second's plane, then
  sequential from it.

Each step solves Problem (9): variables p_i = (x, y, z, r, omega) of every gear of the step,
objective sum (r_i - r_target)^2 + k_reg |p_i - p_bar_i|^2, the paper's meshing, angular
velocity, depth, parallel, non-intersection (tip circles plus a clearance, for gears less
than a face width apart in z) and radius-bound constraints, by SLSQP with analytic
Jacobians. Then teeth are snapped to integers on the common module (ends in the exact
rational ratio, idlers rounded) and the idler centres are re-solved with the radii fixed.
A step that cannot be solved raises GearTrainError naming the pair and the binding
constraint. Lengths mm.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
from scipy.optimize import minimize

from mechhw.errors import GearTrainError

X, Y, Z, R, W = range(5)
_KINDS = ("non-intersection", "angular velocity", "min radius", "max radius", "depth", "mesh", "shaft")


@dataclasses.dataclass
class TrainGear:
    """One gear of a train. center (3,) mm; omega rev per input rev about +z; radius mm (pitch)."""

    name: str
    center: np.ndarray
    omega: Fraction
    radius: float | None = None  # None while free
    target_radius: float | None = None
    teeth: int | None = None
    role: str = "given"  # given | idler | shaft
    shaft: str = ""
    meshes_with: list = dataclasses.field(default_factory=list)

    @property
    def fixed(self) -> bool:
        return self.teeth is not None


@dataclasses.dataclass
class _Step:
    """The gears and connections of one connect() call, as index lists into ``names``."""

    names: list
    p0: np.ndarray  # (n, 5) initial parameters
    free: np.ndarray  # (n, 5) bool: which parameters the optimizer may move
    target: np.ndarray  # (n,) target radius (NaN: no radius term)
    seq: list  # (i, j) meshing pairs
    par: list  # (i, j, sign) parallel pairs; sign * (z_j - z_i) >= h
    apart: list  # (i, j) non-intersection pairs


class GearTrain:
    """Gears placed step by step to connect given gears (Sec. 6.1). See the module docstring."""

    def __init__(self, module: float = 1.5, face_width: float = 5.0, min_teeth: int = 17, max_teeth: int = 120,
                 clearance: float = 1.0, k_reg: float = 1e-3, jacobian: str = "analytic"):
        self.module, self.h, self.clearance, self.k_reg = float(module), float(face_width), float(clearance), k_reg
        self.min_teeth, self.max_teeth = int(min_teeth), int(max_teeth)
        self.jacobian = jacobian  # "analytic" or "fd" (finite differences, the benchmark's baseline)
        self.gears: dict[str, TrainGear] = {}
        self.sqp_iterations = 0

    @property
    def r_min(self) -> float:
        return self.module * self.min_teeth / 2

    @property
    def r_max(self) -> float:
        return self.module * self.max_teeth / 2

    # ----- building -----------------------------------------------------------------------
    def add_gear(self, name: str, center, omega, radius: float | None = None, target_radius: float | None = None,
                 teeth: int | None = None) -> TrainGear:
        """A given gear: centre (3,) mm (z along its axis), required omega, optional fixed teeth or radius target."""
        if name in self.gears:
            raise GearTrainError((name, name), "name", "a gear of this name exists already")
        c = np.asarray(center, float).ravel()
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise GearTrainError((name, name), "center", "must be three finite numbers (mm)")
        om = Fraction(omega).limit_denominator(100_000) if not isinstance(omega, Fraction) else omega
        if om == 0:
            raise GearTrainError((name, name), "angular velocity", "a gear to connect must turn (omega != 0)")
        if radius is not None and teeth is None:
            teeth = round(2 * radius / self.module)
        g = TrainGear(name, c, om, None if teeth is None else self.module * teeth / 2,
                      target_radius if target_radius is not None else radius, teeth, "given", name)
        if g.target_radius is None and teeth is None:
            raise GearTrainError((name, name), "radius", "give its teeth, a radius or a target radius")
        self.gears[name] = g
        return g

    def connect(self, a: str, b: str) -> list[str]:
        """Connect gear ``a`` to gear ``b``; returns the names of the gears added."""
        for n in (a, b):
            if n not in self.gears:
                raise GearTrainError((a, b), "name", f"no gear named {n!r}")
        ga, gb = self.gears[a], self.gears[b]
        dxy = float(np.hypot(*(gb.center[:2] - ga.center[:2])))
        dz = float(gb.center[2] - ga.center[2])
        if dxy < 1e-9:
            self._parallel(a, b)
            return []
        if abs(dz) < 1e-9:
            return self._sequential(a, b, [])
        self._check_depth((a, b), dz)
        if not ga.fixed:  # a's own plane is not part of this step: it keeps its target size
            self._set_teeth(ga, self._nearest_teeth(ga.target_radius))
        mate = next((g.name for g in self.gears.values() if g.shaft == ga.shaft and g.fixed
                     and abs(g.center[2] - gb.center[2]) < 1e-9), None)
        if mate is not None:  # a's shaft already carries a gear in b's plane: connect from that one
            return self._sequential(mate, b, [], pair=(a, b))
        s = self._unique(f"{a}>{b}")
        sg = TrainGear(s, np.array([*ga.center[:2], gb.center[2]]), ga.omega, None,
                       ga.radius if ga.radius is not None else ga.target_radius, None, "shaft", ga.shaft)
        self.gears[s] = sg
        try:
            return [s] + self._sequential(s, b, [(a, s)])
        except GearTrainError:
            del self.gears[s]
            raise

    def _check_depth(self, pair, dz):
        if abs(dz) < self.h:
            raise GearTrainError(pair, "depth", f"planes {abs(dz):g} mm apart, closer than the face width {self.h:g} mm")

    def _parallel(self, a: str, b: str) -> None:
        ga, gb = self.gears[a], self.gears[b]
        if ga.omega != gb.omega:
            raise GearTrainError((a, b), "angular velocity",
                                 f"on one axis they share a shaft, but omega {ga.omega} != {gb.omega}")
        self._check_depth((a, b), gb.center[2] - ga.center[2])
        for g in (ga, gb):
            if not g.fixed:
                self._set_teeth(g, self._nearest_teeth(g.target_radius))
        old = gb.shaft
        for g in self.gears.values():
            if g.shaft == old:
                g.shaft = ga.shaft

    def _nearest_teeth(self, r: float) -> int:
        return int(min(self.max_teeth, max(self.min_teeth, round(2 * r / self.module))))

    def _set_teeth(self, g: TrainGear, z: int) -> None:
        g.teeth, g.radius = int(z), self.module * int(z) / 2

    # ----- sequential connection ---------------------------------------------------------------
    def _unique(self, name: str) -> str:
        k, out = 1, name
        while out in self.gears:
            k += 1
            out = f"{name}.{k}"
        return out

    def _sequential(self, a: str, b: str, parallel: list, pair=None) -> list[str]:
        ga, gb = self.gears[a], self.gears[b]
        pair = pair or (parallel[0][0] if parallel else a, b)
        same_way = (ga.omega > 0) == (gb.omega > 0)
        q = abs(gb.omega / ga.omega)  # r_a / r_b = |omega_b / omega_a| = q
        if ga.fixed and gb.fixed and ga.teeth * abs(ga.omega) != gb.teeth * abs(gb.omega):
            raise GearTrainError(pair, "angular velocity", f"fixed teeth {ga.teeth} and {gb.teeth} cannot turn at "
                                                           f"{ga.omega} and {gb.omega} through idlers")
        if ga.fixed != gb.fixed:  # the free end's teeth follow from the ratio: check them before solving
            za, zb = self._end_teeth(ga, gb, None, None)
            if za is None:
                fx, fr = (ga, gb) if ga.fixed else (gb, ga)
                need = Fraction(fx.teeth) * abs(fx.omega / fr.omega)
                raise GearTrainError(pair, "min radius" if need < self.min_teeth else
                                     ("max radius" if need > self.max_teeth else "angular velocity"),
                                     f"{fr.name} would need {float(need):g} teeth to turn at {fr.omega} against "
                                     f"{fx.name}'s {fx.teeth} at {fx.omega} (integer, {self.min_teeth} to {self.max_teeth})")
        ra = ga.radius if ga.fixed else None
        rb = gb.radius if gb.fixed else None
        if ra is None and rb is None:
            ra = math.sqrt(ga.target_radius * gb.target_radius * q)
        ra = ra if ra is not None else rb * q
        rb = rb if rb is not None else ra / q
        d = float(np.hypot(*(gb.center[:2] - ga.center[:2])))
        gap = d - ra - rb
        n = 1 if same_way else (0 if self._direct_possible(ga, gb, d) else 2)
        if n and ga.fixed and gb.fixed and d < ra + rb + 2 * self.module + self.clearance:
            raise GearTrainError(pair, "non-intersection", f"{a} and {b} are {d:.4g} mm apart: their tips overlap "
                                                           f"(>= {ra + rb + 2 * self.module + self.clearance:.4g} mm "
                                                           f"needed) and they do not mesh directly")
        while n and gap > 2 * n * self.r_max * 0.95:
            n += 2
        last = None
        for n_try in (n, n + 2):
            for side in (1, -1):
                try:
                    return self._solve_chain(a, b, parallel, pair, n_try, side, ra, rb)
                except GearTrainError as e:
                    last = e
        raise last

    def _direct_possible(self, ga: TrainGear, gb: TrainGear, d: float) -> bool:
        """A direct mesh survives the integer snap only if the distance is m (z_a + z_b) / 2 exactly."""
        za, zb = self._end_teeth(ga, gb, None, None, exact_distance=d)
        return za is not None

    def _end_teeth(self, ga, gb, ra, rb, exact_distance=None):
        """Integer teeth of the chain's ends with z_a |omega_a| = z_b |omega_b| near radii (ra, rb)."""
        m = self.module
        q = abs(gb.omega / ga.omega)  # z_a / z_b = q = P / Q
        P, Q = q.numerator, q.denominator
        if ga.fixed and gb.fixed:
            za, zb = ga.teeth, gb.teeth
        elif ga.fixed or gb.fixed:
            za = ga.teeth if ga.fixed else None
            zb = gb.teeth if gb.fixed else None
            other = Fraction(za) / q if za is not None else Fraction(zb) * q
            if other.denominator != 1 or not self.min_teeth <= other <= self.max_teeth:
                return None, None
            za, zb = (za, int(other)) if za is not None else (int(other), zb)
        else:
            k_lo = max(math.ceil(self.min_teeth / min(P, Q)), 1)
            k_hi = self.max_teeth // max(P, Q)
            if k_hi < k_lo:
                return None, None
            if exact_distance is not None:
                kf = 2 * exact_distance / (m * (P + Q))
                k = round(kf)
                return (k * P, k * Q) if abs(kf - k) < 1e-9 * max(1, kf) and k_lo <= k <= k_hi else (None, None)
            ks = np.arange(k_lo, k_hi + 1)
            cost = (m * ks * P / 2 - ra) ** 2 + (m * ks * Q / 2 - rb) ** 2
            k = int(ks[np.argmin(cost)])
            za, zb = k * P, k * Q
        if exact_distance is not None and abs(m * (za + zb) / 2 - exact_distance) > 1e-9 * exact_distance:
            return None, None
        return za, zb

    def _solve_chain(self, a, b, parallel, pair, n, side, ra, rb) -> list[str]:
        ga, gb = self.gears[a], self.gears[b]
        ca, cb = ga.center[:2], gb.center[:2]
        d = float(np.hypot(*(cb - ca)))
        gap = d - ra - rb
        r_t = float(np.clip(gap / (2 * n), self.r_min, self.r_max)) if n else 0.0
        stem = self._unique(f"{pair[0]}~{pair[1]}")
        names = [f"{stem}#{k + 1}" for k in range(n)]
        links = np.array([ra + r_t] + [2 * r_t] * (n - 1) + [r_t + rb]) if n else np.array([d])
        pts = _arch(ca, cb, links, side)
        chain = [a] + names + [b]
        om = [float(ga.omega)]
        for k in range(n):  # idlers turn alternately; |omega r| is shared along the chain (initial guess)
            om.append(-om[-1] * (ra if k == 0 else r_t) / r_t)
        om = [Fraction(w).limit_denominator(10**6) for w in om]
        new = [TrainGear(nm, np.array([*pts[k + 1], ga.center[2]]), om[k + 1], None, r_t, None, "idler", nm)
               for k, nm in enumerate(names)]
        # ---- Problem (9), continuous
        step = self._build_step(chain, new, parallel, {a: ra, b: rb})
        p = self._solve(step, pair)
        # ---- snap to integer teeth, re-solve the idler centres with the radii fixed
        idx = {nm: i for i, nm in enumerate(step.names)}
        ga_r, gb_r = p[idx[a], R], p[idx[b], R]
        za, zb = self._end_teeth(ga, gb, ga_r, gb_r, exact_distance=d if n == 0 else None)
        if za is None:
            raise GearTrainError(pair, "angular velocity",
                                 f"no integer teeth in [{self.min_teeth}, {self.max_teeth}] turn {a} at {ga.omega} "
                                 f"and {b} at {gb.omega} on module {self.module:g}")
        zs = [za] + [self._nearest_teeth(p[idx[nm], R]) for nm in names] + [zb]
        err = GearTrainError(pair, "mesh", "the idlers' integer teeth cannot close the chain")
        p2 = None
        for bump in range(3):  # idlers rounded, then one and two teeth more (a straight chain may fall short)
            zz = [zs[0]] + [min(self.max_teeth, z + bump) for z in zs[1:-1]] + [zs[-1]]
            radii = np.array([self.module * z / 2 for z in zz])
            links = radii[:-1] + radii[1:]
            if n and links.sum() < d - 1e-9:
                continue
            arch = _arch(ca, cb, links if n else np.array([d]), side)
            starts = ("arch",) if n == 1 else ("solved", "arch")  # one idler: the triangle is exact
            for start in starts:
                snapped = p.copy()
                for k, nm in enumerate(chain):
                    snapped[idx[nm], R] = radii[k]
                    if start == "arch":
                        snapped[idx[nm], [X, Y]] = arch[k]
                for (i, j, _) in step.par:  # the shaft gear follows its shaft exactly
                    snapped[j, [X, Y]] = snapped[i, [X, Y]]
                free = np.zeros_like(step.free)
                if n > 1:
                    for nm in names:
                        free[idx[nm], [X, Y]] = True
                s2 = dataclasses.replace(step, p0=snapped, free=free, target=np.full(len(step.names), np.nan))
                try:
                    p2 = self._solve(s2, pair, omega=False, maxiter=100)
                    break
                except GearTrainError as e:
                    err = e
            if p2 is not None:
                break
        if p2 is None:
            raise err
        # ---- commit: teeth, centres, exact angular velocities, meshes, shafts
        omegas = [ga.omega]
        for k in range(1, len(chain)):
            omegas.append(-omegas[-1] * Fraction(zz[k - 1], zz[k]))
        if omegas[-1] != gb.omega:  # cannot happen with _end_teeth; kept as a guard
            raise GearTrainError(pair, "angular velocity", f"{b} would turn at {omegas[-1]}, not {gb.omega}")
        for k, (nm, z) in enumerate(zip(chain, zz)):
            g = self.gears.get(nm) or new[k - 1]
            g.omega = omegas[k]
            if not g.fixed:
                self._set_teeth(g, z)
            g.center = np.array([p2[idx[nm], X], p2[idx[nm], Y], g.center[2]])
            self.gears[nm] = g
        for u, v in zip(chain[:-1], chain[1:]):
            self.gears[u].meshes_with.append(v)
            self.gears[v].meshes_with.append(u)
        for (u, s) in parallel:
            self.gears[s].shaft = self.gears[u].shaft
        return names

    # ----- Problem (9) ---------------------------------------------------------------------
    def _build_step(self, chain, new, parallel, radii) -> _Step:
        """The step's gears: the chain, the parallel partners and every fixed gear near its plane."""
        by = dict(self.gears)
        by.update({g.name: g for g in new})
        names = list(dict.fromkeys([*(u for u, _ in parallel), *chain]))
        n_step = len(names)
        z0 = by[chain[0]].center[2]
        names += [n for n, g in self.gears.items() if n not in names and abs(g.center[2] - z0) < self.h]
        n = len(names)
        idx = {nm: i for i, nm in enumerate(names)}
        p0 = np.zeros((n, 5))
        free = np.zeros((n, 5), bool)
        target = np.full(n, np.nan)
        for i, nm in enumerate(names):
            g = by[nm]
            r = g.radius if g.fixed else radii.get(nm, g.target_radius)
            p0[i] = [*g.center, r, float(g.omega)]
            if not g.fixed and i < n_step:  # bystanders not sized yet are obstacles at their target radius
                target[i] = g.target_radius
                free[i, R] = True
                if g.role in ("idler", "shaft"):  # an idler's plane is its chain's: z stays put
                    free[i] = [True, True, g.role == "shaft", True, True]
        seq = [(idx[u], idx[v]) for u, v in zip(chain[:-1], chain[1:])]
        par = [(idx[u], idx[s], 1.0 if by[s].center[2] >= by[u].center[2] else -1.0) for u, s in parallel]
        linked = {frozenset(e[:2]) for e in seq} | {frozenset(e[:2]) for e in par}
        for nm in names:
            for other in by[nm].meshes_with:
                if other in idx:
                    linked.add(frozenset((i := idx[nm], idx[other])))
        shafts = {}
        for i, nm in enumerate(names):
            shafts.setdefault(by[nm].shaft or nm, []).append(i)
        for group in shafts.values():
            linked |= {frozenset((i, j)) for i in group for j in group if i != j}
        apart = [(i, j) for i in range(n) for j in range(i + 1, n)
                 if frozenset((i, j)) not in linked and (free[i].any() or free[j].any())
                 and abs(p0[i, Z] - p0[j, Z]) < self.h]
        return _Step(names, p0, free, target, seq, par, apart)

    def _functions(self, step: _Step, omega: bool = True):
        """Objective, equality and inequality functions of Problem (9) with their Jacobians, on x = p[free]."""
        n = len(step.names)
        free = step.free.ravel()
        base = step.p0.ravel().copy()
        pbar = step.p0.copy()
        tgt = np.where(np.isfinite(step.target), step.target, 0.0)
        has_t = np.isfinite(step.target)
        seq = np.array(step.seq, int).reshape(-1, 2)
        par = np.array([(i, j) for i, j, _ in step.par], int).reshape(-1, 2)
        psg = np.array([s for *_, s in step.par], float)
        apart = np.array(step.apart, int).reshape(-1, 2)
        m, h, cl, k = self.module, self.h, self.clearance, self.k_reg
        r_lo, r_hi = self.r_min, self.r_max
        rfree = np.flatnonzero(step.free[:, R])
        nv = int(free.sum())

        def full(x):
            v = base.copy()
            v[free] = x
            return v.reshape(n, 5)

        def cols(J):  # (rows, n, 5) -> (rows, nv)
            return J.reshape(len(J), -1)[:, free]

        def dist(P, pairs):
            dxy = P[pairs[:, 1], :2] - P[pairs[:, 0], :2]
            return dxy, np.maximum(np.hypot(dxy[:, 0], dxy[:, 1]), 1e-12)

        def obj(x):
            P = full(x)
            dr = np.where(has_t, P[:, R] - tgt, 0.0)
            return float(dr @ dr + k * np.sum((P - pbar) ** 2))

        def obj_jac(x):
            P = full(x)
            G = 2 * k * (P - pbar)
            G[:, R] += 2 * np.where(has_t, P[:, R] - tgt, 0.0)
            return G.ravel()[free]

        def eq(x):
            P = full(x)
            i, j = seq[:, 0], seq[:, 1]
            _, dd = dist(P, seq)
            out = [P[i, Z] - P[j, Z], dd - P[i, R] - P[j, R]]
            if omega:
                out.append(P[i, R] * P[i, W] + P[j, R] * P[j, W])
            a, b = par[:, 0], par[:, 1]
            out += [P[a, X] - P[b, X], P[a, Y] - P[b, Y]]
            if omega:
                out.append(P[a, W] - P[b, W])
            return np.concatenate(out)

        def eq_jac(x):
            P = full(x)
            i, j = seq[:, 0], seq[:, 1]
            rows = []
            ns = len(seq)
            Jd = np.zeros((ns, n, 5))
            Jd[np.arange(ns), i, Z], Jd[np.arange(ns), j, Z] = 1.0, -1.0
            rows.append(Jd)
            dxy, dd = dist(P, seq)
            Jm = np.zeros((ns, n, 5))
            e = dxy / dd[:, None]
            Jm[np.arange(ns), j, X], Jm[np.arange(ns), j, Y] = e[:, 0], e[:, 1]
            Jm[np.arange(ns), i, X], Jm[np.arange(ns), i, Y] = -e[:, 0], -e[:, 1]
            Jm[np.arange(ns), i, R] -= 1.0
            Jm[np.arange(ns), j, R] -= 1.0
            rows.append(Jm)
            if omega:
                Jw = np.zeros((ns, n, 5))
                Jw[np.arange(ns), i, R], Jw[np.arange(ns), i, W] = P[i, W], P[i, R]
                Jw[np.arange(ns), j, R], Jw[np.arange(ns), j, W] = P[j, W], P[j, R]
                rows.append(Jw)
            npar = len(par)
            for c in ([X, Y, W] if omega else [X, Y]):
                Jp = np.zeros((npar, n, 5))
                Jp[np.arange(npar), par[:, 0], c], Jp[np.arange(npar), par[:, 1], c] = 1.0, -1.0
                rows.append(Jp)
            return cols(np.concatenate(rows))

        def ineq(x):
            P = full(x)
            _, dd = dist(P, apart)
            a, b = par[:, 0], par[:, 1]
            return np.concatenate([dd - P[apart[:, 0], R] - P[apart[:, 1], R] - 2 * m - cl,
                                   psg * (P[b, Z] - P[a, Z]) - h,
                                   P[rfree, R] - r_lo, r_hi - P[rfree, R]])

        def ineq_jac(x):
            P = full(x)
            na, npar, nr = len(apart), len(par), len(rfree)
            J = np.zeros((na + npar + 2 * nr, n, 5))
            dxy, dd = dist(P, apart)
            e = dxy / dd[:, None]
            t = np.arange(na)
            J[t, apart[:, 1], X], J[t, apart[:, 1], Y] = e[:, 0], e[:, 1]
            J[t, apart[:, 0], X], J[t, apart[:, 0], Y] = -e[:, 0], -e[:, 1]
            J[t, apart[:, 0], R] -= 1.0
            J[t, apart[:, 1], R] -= 1.0
            t = na + np.arange(npar)
            J[t, par[:, 1], Z], J[t, par[:, 0], Z] = psg, -psg
            t = na + npar + np.arange(nr)
            J[t, rfree, R] = 1.0
            J[t + nr, rfree, R] = -1.0
            return cols(J)

        labels_eq = ([f"depth {step.names[i]}/{step.names[j]}" for i, j in seq]
                     + [f"mesh {step.names[i]}/{step.names[j]}" for i, j in seq]
                     + ([f"angular velocity {step.names[i]}/{step.names[j]}" for i, j in seq] if omega else [])
                     + [f"shaft {step.names[i]}/{step.names[j]}" for i, j in par] * (3 if omega else 2))
        labels_in = ([f"non-intersection {step.names[i]}/{step.names[j]}" for i, j in apart]
                     + [f"depth {step.names[i]}/{step.names[j]}" for i, j in par]
                     + [f"min radius {step.names[i]}" for i in rfree] + [f"max radius {step.names[i]}" for i in rfree])
        return full, obj, obj_jac, eq, eq_jac, ineq, ineq_jac, labels_eq, labels_in, nv

    def _solve(self, step: _Step, pair, omega: bool = True, maxiter: int = 300) -> np.ndarray:
        """Solve one step's Problem (9); (n, 5) parameters, or GearTrainError naming the binding constraint."""
        full, obj, obj_jac, eq, eq_jac, ineq, ineq_jac, leq, lin, nv = self._functions(step, omega)
        x0 = step.p0.ravel()[step.free.ravel()]
        if nv == 0:
            x = x0
        else:
            fd = self.jacobian == "fd"
            live_e = np.flatnonzero(np.abs(eq_jac(x0)).sum(1) > 0)  # rows on fixed parameters only are
            live_i = np.flatnonzero(np.abs(ineq_jac(x0)).sum(1) > 0)  # constants: checked below, not solved
            cons = [{"type": "eq", "fun": lambda x: eq(x)[live_e],
                     **({} if fd else {"jac": lambda x: eq_jac(x)[live_e]})},
                    {"type": "ineq", "fun": lambda x: ineq(x)[live_i],
                     **({} if fd else {"jac": lambda x: ineq_jac(x)[live_i]})}]
            cons = [c for c, k in zip(cons, (live_e, live_i)) if len(k)]
            res = minimize(obj, x0, jac=None if fd else obj_jac, constraints=cons, method="SLSQP",
                           options={"maxiter": maxiter, "ftol": 1e-12})
            self.sqp_iterations += int(res.nit)
            x = res.x
            for _ in range(4 if len(live_e) else 0):  # SLSQP stops near, not on, the equalities
                r = eq(x)[live_e]  # (its ftol is on the objective): minimum-norm Newton steps onto them
                if np.abs(r).max() <= 1e-12:
                    break
                x = x - np.linalg.lstsq(eq_jac(x)[live_e], r, rcond=None)[0]
        e, g = eq(x), ineq(x)
        viol = np.concatenate([np.abs(e), np.maximum(-g, 0.0)])
        if len(viol) and viol.max() > 1e-6:
            k = int(np.argmax(viol))
            label = (leq + lin)[k]
            kind = next(c for c in _KINDS if label.startswith(c))
            raise GearTrainError(pair, kind, f"{label} is violated by {viol[k]:.3g} (the constraint that binds)")
        return full(x)

    # ----- output ----------------------------------------------------------------------------
    def result(self) -> list[dict]:
        """Every gear as a plain dict: name, teeth, module, center [x, y, z] mm, axis, meshes_with,
        shaft, omega (exact, "p/q" rev per input rev), radius (pitch, mm), role."""
        out = []
        for g in self.gears.values():
            if g.teeth is None:
                continue
            out.append({"name": g.name, "teeth": int(g.teeth), "module": self.module,
                        "center": [float(v) for v in g.center], "axis": [0.0, 0.0, 1.0],
                        "meshes_with": list(g.meshes_with), "shaft": g.shaft, "omega": str(g.omega),
                        "radius": self.module * g.teeth / 2, "role": g.role})
        return out


def _arch(ca, cb, links, side: int) -> np.ndarray:
    """Points (n+1, 2) from ca to cb joined by segments of the given lengths (mm), bent into an
    arch on ``side`` of ca -> cb when the links are longer than the distance (initial guess)."""
    ca, cb = np.asarray(ca, float), np.asarray(cb, float)
    d = float(np.hypot(*(cb - ca)))
    e = (cb - ca) / d
    nrm = np.array([-e[1], e[0]]) * side
    t = np.concatenate([[0.0], np.cumsum(links)])
    t = t / t[-1]
    if links.sum() <= d or len(links) == 1:
        return ca + np.outer(t * d, e)
    if len(links) == 2:  # one idler: the triangle closes exactly
        a, b = links
        x = (d * d + a * a - b * b) / (2 * d)
        y = math.sqrt(max(a * a - x * x, 0.0))
        return np.array([ca, ca + x * e + y * nrm, cb])
    lo, hi = 0.0, float(links.sum())
    for _ in range(60):  # arch height so that the polyline is as long as the links together
        H = 0.5 * (lo + hi)
        pts = ca + np.outer(t * d, e) + np.outer(H * np.sin(np.pi * t), nrm)
        if np.sum(np.hypot(*np.diff(pts, axis=0).T)) < links.sum():
            lo = H
        else:
            hi = H
    return pts
