"""Non-circular gear pairs for timing control (paper Sec. 4.3): the phase profile f and the pitch curves.

The user gives samples (alpha1_i, alpha2_i) of the output phase as a function of the input
phase, in revolutions; (0, 0) and (1, 1) are added so one input turn is one output turn.
f(a) = a + g(a) with g periodic (period 1) interpolated by a periodic cubic spline: f is
C2 across the cycle seam, exactly the paper's conditions f'(0) = f'(1), f''(0) = f''(1)
(the paper reaches them with a thin-plate RBF plus a polynomial). f must increase strictly
(f' > 0), else no pair of pitch curves realises it.

``NoncircularPair`` turns f into the two pitch curves at a centre distance A (r1 + r2 = A,
f' = r1 / r2), analyses them (arc length, curvature, pressure angle, concave stretches) and
lays involute teeth along them. Lengths mm, phases rev, angles rad unless named _deg.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.interpolate import CubicSpline

from mechhw.errors import ProfileError

TWO_PI = 2.0 * np.pi


class PhaseProfile:
    """Output phase f(a) of a non-circular gear pair, input and output in revolutions."""

    def __init__(self, alpha_in, alpha_out):
        a = np.asarray(alpha_in, float).ravel()
        b = np.asarray(alpha_out, float).ravel()
        if a.shape != b.shape or not np.all(np.isfinite(a)) or not np.all(np.isfinite(b)):
            raise ProfileError("phase profile", "alpha1", "samples must be finite pairs")
        if np.any((a < 0) | (a > 1)):
            raise ProfileError("phase profile", "alpha1", f"input phase {a[(a < 0) | (a > 1)][0]:g} is outside [0, 1] rev")
        ends = (a == 0) | (a == 1)
        if np.any(b[ends] != a[ends]):
            raise ProfileError("phase profile", "alpha2", "a sample at input phase 0 or 1 must have output 0 or 1 "
                                                         "(one input turn is one output turn)")
        keep = ~ends
        a, b = a[keep], b[keep]
        order = np.argsort(a)
        a, b = a[order], b[order]
        if np.any(np.diff(a) <= 0):
            raise ProfileError("phase profile", "alpha1", f"two samples at input phase {a[1:][np.diff(a) <= 0][0]:g}")
        x = np.concatenate([[0.0], a, [1.0]])
        g = np.concatenate([[0.0], b - a, [0.0]])
        self.samples = (x[1:-1], x[1:-1] + g[1:-1])
        self._g = CubicSpline(x, g, bc_type="periodic")
        grid = np.linspace(0, 1, 2049)
        slope = 1 + self._g(grid, 1)
        if slope.min() <= 0:
            raise ProfileError("phase profile", "alpha2",
                               f"must increase everywhere: f' = {slope.min():.3g} at input phase "
                               f"{grid[np.argmin(slope)]:.3f}; space the samples further apart")

    def __call__(self, u):
        """f(u) for input phases u (revolutions, any real: f(u + 1) = f(u) + 1)."""
        u = np.asarray(u, float)
        return u + self._g(u - np.floor(u))

    def derivative(self, u, order: int = 1):
        """d^order f / du^order at input phases u (order 1 to 3; the third is piecewise constant)."""
        u = np.asarray(u, float)
        d = self._g(u - np.floor(u), order)
        return 1 + d if order == 1 else d

    def jet(self, u):
        """(f, df, d2f, d3f) at input phases u in one pass over the spline's pieces."""
        u = np.asarray(u, float)
        w = u - np.floor(u)
        x, c = self._g.x, self._g.c
        k = np.clip(np.searchsorted(x, w, side="right") - 1, 0, len(x) - 2)
        t = w - x[k]
        c3, c2, c1, c0 = c[0, k], c[1, k], c[2, k], c[3, k]
        return (u + ((c3 * t + c2) * t + c1) * t + c0, 1 + (3 * c3 * t + 2 * c2) * t + c1,
                6 * c3 * t + 2 * c2, 6 * c3)

    def inverse(self, v, iterations: int = 30):
        """u with f(u) = v (Newton; f' > 0 so the solution is unique)."""
        v = np.asarray(v, float)
        u = v.copy()
        for _ in range(iterations):
            u = u - (self(u) - v) / self.derivative(u)
        return u

    def radians(self, alpha_b):
        """The Phase.profile form: (f, df/dalpha) for angles in radians."""
        u = np.asarray(alpha_b, float) / TWO_PI
        return TWO_PI * self(u), self.derivative(u)

    def pitch_radii(self, distance: float, u):
        """Pitch radii (r1, r2) of the pair at input phase u, centre distance ``distance``:
        r1 + r2 = distance and f' = r1 / r2."""
        d = self.derivative(u)
        return distance * d / (1 + d), distance / (1 + d)


# ----- the pair of pitch curves -------------------------------------------------------------
DEFAULT_MODULE = 1.5  # mm: FDM prints it reliably (the minimum is involute.MIN_MODULE)
MIN_EQUIVALENT_TEETH = 12  # a convex stretch must curve no tighter than a 12-tooth spur gear
MIN_INTERNAL_MARGIN = 5.0  # concave stretch: |rho| - rho of the mate >= 5 modules (internal-gear interference)
MAX_TOOTH_SHAPES = 12  # distinct equivalent spur gears whose teeth are laid on one pitch curve


@dataclasses.dataclass(frozen=True)
class PairGeometry:
    """Analysis of the pitch curves of a non-circular pair (lengths mm, angles deg, phases rev)."""

    arc_length: tuple[float, float]  # per revolution, gear 1 and gear 2, each its own sampled polyline
    radius_range: tuple[tuple[float, float], tuple[float, float]]  # (min, max) pitch radius per gear
    min_convex_radius: tuple[float, float]  # smallest radius of curvature where convex (inf: nowhere)
    min_concave_radius: tuple[float | None, float | None]  # smallest |radius| where concave, None if never
    concave: tuple[list, list]  # input-phase intervals [u0, u1] where each pitch curve is concave
    pressure_angle: tuple[float, float]  # (min, max) over both flanks and the cycle, deg


class NoncircularPair:
    """Two non-circular gears realising ``profile`` at centre distance ``distance`` (mm), Sec. 4.3.

    Gear 1 turns about the origin by +2 pi u (input phase u, rev), gear 2 about (distance, 0)
    by -2 pi f(u): they mesh on the line of centres, r1(u) + r2(u) = distance and
    f'(u) = r1 / r2. Body frames coincide with the world at phase 0. Pitch curve 1 is the
    polar curve (r1(u), -2 pi u) about gear 1's axis; pitch curve 2 is (r2(u), pi + 2 pi f(u))
    about gear 2's. Both are traced with the same arc length s(u) (rolling without slip).
    """

    def __init__(self, profile: PhaseProfile, distance: float, pressure_angle: float = math.radians(20.0)):
        if not distance > 0:
            raise ProfileError("pair", "distance", f"centre distance must be > 0 mm, got {distance!r}")
        self.profile, self.distance, self.pressure_angle = profile, float(distance), float(pressure_angle)
        self._cache: dict = {}

    # --- radii and their derivatives in u ---------------------------------------------------
    def radii(self, u):
        """(r1, r2) pitch radii (mm) where the gears touch at input phase u (rev), arrays like u."""
        return self.profile.pitch_radii(self.distance, u)

    def _r1_derivs(self, u):
        A = self.distance
        f, d1, d2, d3 = self.profile.jet(u)
        r = A * d1 / (1 + d1)
        ru = A * d2 / (1 + d1) ** 2
        ruu = A * (d3 * (1 + d1) - 2 * d2 ** 2) / (1 + d1) ** 3
        return r, ru, ruu, d1, d2, f

    def _polar(self, gear: int, u):
        """(r, dr/dtheta, d2r/dtheta2, theta) of pitch curve ``gear`` (1 or 2) at input phases u."""
        r1, r1u, r1uu, d1, d2, f = self._r1_derivs(u)
        if gear == 1:
            return r1, -r1u / TWO_PI, r1uu / TWO_PI ** 2, -TWO_PI * np.asarray(u, float)
        r2, r2u, r2uu = self.distance - r1, -r1u, -r1uu
        return (r2, r2u / (TWO_PI * d1), (r2uu * d1 - r2u * d2) / (TWO_PI ** 2 * d1 ** 3), np.pi + TWO_PI * f)

    def pitch_curve(self, gear: int, u) -> np.ndarray:
        """Points (n, 2) of pitch curve ``gear`` in its body frame (mm, about its own axis) at phases u."""
        r, _, _, th = self._polar(gear, np.asarray(u, float))
        return np.stack([r * np.cos(th), r * np.sin(th)], -1)

    def speed(self, u):
        """ds/du (mm per rev of input) of the contact point along either pitch curve."""
        r1, r1u, *_ = self._r1_derivs(u)
        return np.hypot(TWO_PI * r1, r1u)

    def arc_table(self, n: int = 4096):
        """Dense table (u (n+1,), s (n+1,)): arc length from phase 0 (Simpson on the speed), mm."""
        key = ("arc", n)
        if key not in self._cache:
            self._cache[key] = self._arc_table(n)
        return self._cache[key]

    def _arc_table(self, n: int):
        u = np.linspace(0.0, 1.0, 2 * n + 1)
        v = self.speed(u)
        h = 1.0 / (2 * n)
        seg = h / 3 * (v[0:-2:2] + 4 * v[1:-1:2] + v[2::2])
        return u[::2], np.concatenate([[0.0], np.cumsum(seg)])

    def arc_length(self) -> float:
        """Pitch-curve length per revolution (mm), the same for both gears."""
        return float(self.arc_table()[1][-1])

    def curvature_radius(self, gear: int, u):
        """Signed radius of curvature (mm) of pitch curve ``gear`` at phases u: > 0 convex, < 0 concave."""
        r, rt, rtt, _ = self._polar(gear, np.asarray(u, float))
        return (r * r + rt * rt) ** 1.5 / (r * r + 2 * rt * rt - r * rtt)

    def transmission_angle(self, u):
        """Angle (rad) between the pitch-curve tangent at the contact and the normal to the line of centres."""
        r, rt, _, _ = self._polar(1, np.asarray(u, float))
        return np.arctan2(rt, r)

    def frames(self, gear: int, s):
        """Contact frames along pitch curve ``gear`` (1 or 2) at arc lengths s (n,) mm from the
        phase-0 contact (any real: taken mod the length), in the gear's body frame: points (n, 2),
        unit tangents (n, 2) pointing the way s grows, outward unit normals (n, 2)."""
        u_tab, s_tab = self.arc_table()
        u = np.interp(np.mod(np.asarray(s, float), s_tab[-1]), s_tab, u_tab)
        r, rt, _, th = self._polar(gear, u)
        c, si = np.cos(th), np.sin(th)
        tx, ty = rt * c - r * si, rt * si + r * c  # d/dtheta: theta falls with u on gear 1, grows on gear 2
        norm = np.hypot(tx, ty)
        sign = -1.0 if gear == 1 else 1.0
        t = sign * np.stack([tx, ty], -1) / norm[:, None]
        n = np.stack([ty, -tx], -1) / norm[:, None]  # outward: the curve runs counter-clockwise in theta
        return np.stack([r * c, r * si], -1), t, n

    def phase_at(self, s):
        """Input phase u (n,) rev at which the contact is s (n,) mm along both pitch curves (s in [0, L])."""
        u_tab, s_tab = self.arc_table()
        return np.interp(np.asarray(s, float), s_tab, u_tab)

    def relative_pose(self, u):
        """Gear 1's body frame seen from gear 2's at input phases u (n,) rev: (angle (n,) rad,
        offset (n, 2) mm), so a point q of gear 1 sits at R(angle) q + offset in gear 2's frame."""
        u = np.asarray(u, float)
        f = self.profile(u)
        b = -TWO_PI * f  # gear 2's rotation; gear 1's is 2 pi u
        return TWO_PI * u - b, -self.distance * np.stack([np.cos(-b), np.sin(-b)], -1)

    def phase_connection(self, alpha):
        """Phase.profile form for gear 2 driven by gear 1 (angles rad): gear 2 turns the other way,
        alpha2 = -2 pi f(alpha1 / 2 pi); returns (alpha2, d alpha2 / d alpha1)."""
        f, d = self.profile.radians(alpha)
        return -f, -d

    # --- analysis -----------------------------------------------------------------------------
    def geometry(self, n: int = 4096) -> PairGeometry:
        u = (np.arange(n) + 0.5) / n
        rho = [self.curvature_radius(g, u) for g in (1, 2)]
        r1, r2 = self.radii(u)
        mu = np.abs(self.transmission_angle(u)).max()
        a0 = math.degrees(self.pressure_angle)
        dense = np.linspace(0.0, 1.0, 2 * n + 1)  # each gear's own closed polyline, measured apart
        L = tuple(float(np.hypot(*np.diff(self.pitch_curve(k, dense), axis=0).T).sum()) for k in (1, 2))
        conv = tuple(float(x[x > 0].min()) if np.any(x > 0) else math.inf for x in rho)
        conc = tuple(float(-x[x < 0].max()) if np.any(x < 0) else None for x in rho)
        return PairGeometry(L, ((float(r1.min()), float(r1.max())), (float(r2.min()), float(r2.max()))),
                            conv, conc, tuple(_intervals(u, x < 0) for x in rho),
                            (a0 - math.degrees(mu), a0 + math.degrees(mu)))

    def fit_teeth(self, teeth: int | None = None, module: float | None = None,
                  min_module: float = 1.0) -> tuple[int, float]:
        """Tooth count N and module m with arc length / N = pi m on both pitch curves, checked
        against the curvature rules above. ProfileError (field ``--teeth`` / ``--module``) if none fits."""
        L = self.arc_length()
        if teeth is not None and (not isinstance(teeth, (int, np.integer)) or teeth < 3):
            raise ProfileError("--teeth", "teeth", f"must be an integer >= 3, got {teeth!r}")
        if module is not None and not module > 0:
            raise ProfileError("--module", "module", f"must be > 0 mm, got {module!r}")
        if teeth is None:
            teeth = max(3, round(L / (math.pi * (module or DEFAULT_MODULE))))
            m = L / (math.pi * teeth)
        else:
            m = L / (math.pi * teeth)
            if module is not None and abs(m - module) > 1e-3 * module:
                raise ProfileError("--teeth", "teeth", f"{teeth} teeth on pitch curves {L:.3f} mm long give module "
                                                       f"{m:.4g} mm, not --module {module:g} (arc length / N = pi m); "
                                                       f"give one of the two")
        if m < min_module:
            raise ProfileError("--teeth", "teeth", f"{teeth} teeth on {L:.3f} mm give module {m:.3g} mm, under the "
                                                   f"printable {min_module:g} mm: use at most "
                                                   f"{int(L / (math.pi * min_module))}")
        self.check_teeth(teeth, m)
        return int(teeth), float(m)

    def check_teeth(self, teeth: int, module: float, n: int = 4096) -> None:
        """ProfileError naming the gear and the rule a tooth of ``module`` (mm) breaks on the pitch curves."""
        u = (np.arange(n) + 0.5) / n
        r = self.radii(u)
        rho = [self.curvature_radius(g, u) for g in (1, 2)]
        for g in (0, 1):
            name = f"gear {g + 1}"
            if r[g].min() < 2.25 * module:
                raise ProfileError(name, "root", f"pitch radius {r[g].min():.3g} mm leaves no root for module "
                                                 f"{module:.3g} mm teeth (needs >= {2.25 * module:.3g} mm); "
                                                 f"use more teeth or a gentler profile")
            convex = rho[g] > 0
            if np.any(convex):
                k = np.argmin(np.where(convex, rho[g], np.inf))
                if 2 * rho[g][k] / module < MIN_EQUIVALENT_TEETH:
                    raise ProfileError(name, "radius of curvature",
                                       f"{rho[g][k]:.3g} mm at input phase {u[k]:.3f} is under "
                                       f"{MIN_EQUIVALENT_TEETH / 2:g} modules ({MIN_EQUIVALENT_TEETH / 2 * module:.3g} mm); "
                                       f"use more teeth (a smaller module) or a gentler profile")
            concave = rho[g] < 0
            if np.any(concave):
                margin = -rho[g][concave] - np.abs(rho[1 - g][concave])
                k = np.argmin(margin)
                if margin[k] < MIN_INTERNAL_MARGIN * module:
                    raise ProfileError(name, "concave",
                                       f"at input phase {u[concave][k]:.3f} with radius {-rho[g][concave][k]:.3g} mm, "
                                       f"too tight around its mate for module {module:.3g} mm teeth; "
                                       f"use more teeth (a smaller module) or a gentler profile")

    def outlines(self, teeth: int, module: float, n_flank: int = 12) -> tuple[np.ndarray, np.ndarray]:
        """Toothed outlines (n, 2) of gear 1 and gear 2, each in its body frame (mm), at phase 0 CCW.

        Each tooth is the involute tooth of the spur gear whose pitch circle best fits the pitch
        curve at the tooth's centre (tooth count 2 rho / m rounded, 200 on flat or concave
        stretches; at most 12 distinct counts per gear, each tooth taking the nearest), laid along
        the pitch curve: arc length on it and offset along its normal.
        Gear 1 has a tooth centred on the phase-0 contact point, gear 2 a space there.
        """
        from mechhw.design.gears.involute import SpurGear

        u_tab, s_tab = self.arc_table()
        L = s_tab[-1]
        pitch = L / teeth
        out = []
        for g, start in ((1, 0.0), (2, 0.5 * pitch)):
            centres = start + pitch * np.arange(teeth)
            rho = self.curvature_radius(g, np.interp(centres, s_tab, u_tab))
            z_eq = np.rint(np.clip(np.where(rho > 0, 2 * rho / module, 200.0), 3, 200)).astype(int)
            kinds = np.unique(z_eq)
            if len(kinds) > MAX_TOOTH_SHAPES:  # use a few shapes: each tooth takes the nearest in log scale
                keep = kinds[np.unique(np.rint(np.geomspace(1, len(kinds), MAX_TOOTH_SHAPES)).astype(int) - 1)]
                z_eq = keep[np.argmin(np.abs(np.log(z_eq)[:, None] - np.log(keep)[None]), 1)]
            s_all, n_all = [], []
            cache = {}
            for c, z in zip(centres, z_eq):
                if z not in cache:
                    R, psi = SpurGear(module, int(z), self.pressure_angle, 0.0).tooth(n_flank)
                    cache[z] = (R[:-1] - module * z / 2, psi[:-1] * module * z / 2)
                dn, ds = cache[z]
                s_all.append(c + ds)
                n_all.append(dn)
            s = np.concatenate(s_all) % L
            nn = np.concatenate(n_all)
            uu = np.interp(s, s_tab, u_tab)
            p = self.pitch_curve(g, uu)
            r, rt, _, th = self._polar(g, uu)
            tx = rt * np.cos(th) - r * np.sin(th)  # d/dtheta of the point
            ty = rt * np.sin(th) + r * np.cos(th)
            norm = np.hypot(tx, ty)
            nx, ny = ty / norm, -tx / norm  # outward for a curve traced with theta increasing (CCW)
            xy = p + nn[:, None] * np.stack([nx, ny], -1)
            area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
            out.append(xy if area > 0 else xy[::-1].copy())
        return out[0], out[1]


def rack_tooth(module: float, backlash: float, tip_clearance: float, pressure_angle: float = math.radians(20.0),
               top: float = 2.0, n_fillet: int = 10) -> np.ndarray:
    """One tooth of the basic rack that cuts a gear's tooth space (a cutter tooth), CCW (k, 2) mm.

    Rack frame: x along the pitch line, y away from the gear (y = 0 the pitch line), the tooth
    centred on x = 0. Its tip reaches y = -m (1 + c) (the root) with the largest fillet that fits
    the clearance, radius c m / (1 - sin a); its flanks are straight at the pressure angle; its
    width on the pitch line is pi m / 2 + backlash, so the tooth it leaves is thinner by
    ``backlash``; it rises to y = ``top`` m, above the gear's tip (y = m).
    """
    m, a = module, pressure_angle
    c = tip_clearance
    rf = c * m / (1 - math.sin(a))
    w_ref = math.pi * m / 4 + backlash / 2
    y_tip = -m * (1 + c)
    yc = y_tip + rf
    xc = w_ref + yc * math.tan(a) - rf / math.cos(a)
    if xc < 0:
        raise ProfileError("rack", "module", f"module {m:g} mm with backlash {backlash:g} mm leaves no cutter tip")
    t = np.linspace(-math.pi / 2, -a, n_fillet)
    right = np.concatenate([np.stack([xc + rf * np.cos(t), yc + rf * np.sin(t)], -1),
                            [[w_ref + top * m * math.tan(a), top * m]]])
    left = right[::-1] * np.array([-1.0, 1.0])
    return np.concatenate([right, left])


def _intervals(u: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    """Phase intervals [u0, u1] (rev) where ``mask`` holds on the periodic grid ``u`` (half-step cells)."""
    if not mask.any():
        return []
    if mask.all():
        return [[0.0, 1.0]]
    h = 0.5 / len(u)
    edges = np.flatnonzero(np.diff(mask.astype(int), append=mask[:1].astype(int)))
    starts = [(k + 1) % len(u) for k in edges if not mask[k]]
    ends = [k for k in edges if mask[k]]
    out = []
    for s0 in starts:
        e = min((e for e in ends if e >= s0), default=None)
        e = e if e is not None else min(ends)
        out.append([round(float(u[s0] - h), 6), round(float(u[e] + h), 6)])
    return sorted(out)
