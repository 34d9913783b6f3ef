"""Involute spur gears: closed-form geometry and printable tooth outlines (mm, rad).

A gear is generated as a hobbing machine would cut it: a basic rack (pressure angle
``alpha``, addendum ``m``, dedendum ``m (1 + c)``, tip fillet of the largest radius that
fits the clearance ``c m``) rolls on the pitch circle ``r = m z / 2``, its reference line
moved out by the profile shift ``x m``. The flank above the form circle is the exact
involute of the base circle ``r cos(alpha)``; below it the root is the envelope of the
rack's tip fillet (a trochoid's parallel curve), which also shows any undercut. Backlash
thins every tooth by the given arc length on the pitch circle.

FDM defaults (desk printer, 0.4 mm nozzle): module >= 1 mm, backlash 0.15 mm on the pitch
circle, tip clearance 0.25 m.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np

from mechhw.errors import GearError

PRESSURE_ANGLE = math.radians(20.0)
MIN_MODULE = 1.0  # mm, smallest module with usable printed teeth
BACKLASH = 0.15  # mm, arc length on the pitch circle
TIP_CLEARANCE = 0.25  # x module


def involute(a):
    """inv(a) = tan(a) - a for pressure angles a (rad), any shape."""
    a = np.asarray(a, float)
    return np.tan(a) - a


def min_teeth_without_undercut(alpha: float = PRESSURE_ANGLE) -> int:
    """Fewest teeth an unshifted gear has before the rack undercuts it: floor(2 / sin^2(alpha)) (17 at 20 deg)."""
    return math.floor(2.0 / math.sin(alpha) ** 2 + 1e-9)


def undercut_shift(z: int, alpha: float = PRESSURE_ANGLE) -> float:
    """Profile shift coefficient x = (z_min - z) / z_min that keeps a z-tooth gear free of undercut (0 if z >= z_min)."""
    zmin = min_teeth_without_undercut(alpha)
    return max(0.0, (zmin - z) / zmin)


@dataclasses.dataclass(frozen=True)
class SpurGear:
    """An external involute spur gear. Lengths mm, angles rad; ``shift`` is the coefficient x."""

    module: float
    teeth: int
    pressure_angle: float = PRESSURE_ANGLE
    shift: float = 0.0
    backlash: float = BACKLASH
    tip_clearance: float = TIP_CLEARANCE

    def __post_init__(self):
        if not (isinstance(self.teeth, (int, np.integer)) and self.teeth >= 3):
            raise GearError("gear", "teeth", f"needs an integer tooth count >= 3, got {self.teeth!r}")
        if not self.module > 0:
            raise GearError("gear", "module", f"must be > 0 mm, got {self.module!r}")
        if not 0 < self.pressure_angle < math.radians(35):
            raise GearError("gear", "pressure_angle", "must be between 0 and 35 degrees")
        if self.backlash < 0 or self.tip_clearance <= 0:
            raise GearError("gear", "backlash", "backlash must be >= 0 and tip clearance > 0")
        if self.tip_thickness <= 0:
            raise GearError("gear", "shift", f"{self.teeth} teeth with shift {self.shift:g}: the tooth is pointed "
                                             "(tip thickness <= 0); use a smaller shift or more teeth")

    @property
    def pitch_radius(self) -> float:
        return self.module * self.teeth / 2

    @property
    def base_radius(self) -> float:
        return self.pitch_radius * math.cos(self.pressure_angle)

    @property
    def tip_radius(self) -> float:
        return self.pitch_radius + self.module * (1.0 + self.shift)

    @property
    def root_radius(self) -> float:
        return self.pitch_radius - self.module * (1.0 + self.tip_clearance - self.shift)

    @property
    def thickness(self) -> float:
        """Tooth thickness on the pitch circle (arc length, mm): m (pi/2 + 2 x tan a) - backlash."""
        return self.module * (math.pi / 2 + 2 * self.shift * math.tan(self.pressure_angle)) - self.backlash

    def half_angle(self, radius):
        """Half the angular thickness of the involute tooth at ``radius`` (mm, >= base radius), rad."""
        radius = np.asarray(radius, float)
        a_r = np.arccos(np.clip(self.base_radius / radius, -1.0, 1.0))
        return self.thickness / (2 * self.pitch_radius) + involute(self.pressure_angle) - involute(a_r)

    @property
    def tip_thickness(self) -> float:
        """Tooth thickness on the tip circle (arc length, mm)."""
        return float(2 * self.half_angle(self.tip_radius) * self.tip_radius)

    @property
    def undercut(self) -> bool:
        """True when the shift is under the rule (z_min - z) / z_min, i.e. the rack cuts into the flank."""
        return self.shift < undercut_shift(self.teeth, self.pressure_angle) - 1e-12

    def _cuts_below_base(self) -> bool:
        """True when the rack's straight flank reaches past the interference point (exact geometry)."""
        return self._form_depth() > self.pitch_radius * math.sin(self.pressure_angle) ** 2 + 1e-12

    # ----- rack geometry (rack frame: x along the rack, y away from the gear centre) ----------
    def _rack(self):
        m, a, c = self.module, self.pressure_angle, self.tip_clearance
        rf = c * m / (1 - math.sin(a))  # largest tip fillet within the clearance
        w_ref = math.pi * m / 4 + self.backlash / 2  # half cutter-tooth width on the reference line
        y_ref = self.pitch_radius + self.shift * m  # reference line (gear centre at the origin)
        y_tip = self.root_radius
        yc = y_tip + rf
        xc = w_ref - (y_ref - yc) * math.tan(a) - rf / math.cos(a)
        return rf, w_ref, y_ref, xc, yc

    def _form_depth(self) -> float:
        """Depth below the pitch line of the lowest point of the rack's straight flank, mm."""
        rf, _, _, _, yc = self._rack()
        return self.pitch_radius - (yc - rf * math.sin(self.pressure_angle))

    def form_radius(self) -> float:
        """Radius below which the flank is no longer involute (the root fillet begins), mm."""
        a, r = self.pressure_angle, self.pitch_radius
        length = self._form_depth() / math.sin(a)  # along the line of action from the pitch point
        along = r * math.sin(a) - length
        return math.sqrt(self.base_radius ** 2 + max(along, 0.0) ** 2)

    def _fillet_half_angle(self, radii: np.ndarray) -> np.ndarray:
        """Half angular tooth thickness the rack's tip, fillet and sampled flank leave at ``radii`` (exact at
        each sampled cutter point; the involute itself comes from the closed form); inf where none reaches."""
        rf, _, _, xc, yc = self._rack()
        a, r, m = self.pressure_angle, self.pitch_radius, self.module
        # points on the cutter: the tip line, the fillet arc, then the straight flank (whose part
        # beyond the interference point is what undercuts a small gear)
        _, w_ref, y_ref, _, _ = self._rack()
        t = np.linspace(-math.pi / 2, -a, 48)
        yf = np.linspace(yc - rf * math.sin(a), y_ref + m, 64)
        px = np.concatenate([np.linspace(0.0, xc, 8), xc + rf * np.cos(t), w_ref - (y_ref - yf) * math.tan(a)])
        py = np.concatenate([np.full(8, yc - rf), yc + rf * np.sin(t), yf])
        # A cutter point (px, py) sits at (px - r phi, py) rotated by -phi in the gear frame, so its
        # distance from the centre is sqrt((px - r phi)^2 + py^2): at radius R, px - r phi = +-w.
        R = radii[:, None, None]
        w = np.sqrt(np.maximum(R * R - py[None, :, None] ** 2, 0.0)) * np.array([1.0, -1.0])
        phi = (px[None, :, None] - w) / r
        ang = np.arctan2(py[None, :, None], w) - phi - (math.pi / 2 - math.pi / self.teeth)
        ok = (R >= np.abs(py)[None, :, None]) & (np.abs(phi) <= math.pi / 2)
        return np.where(ok, ang, np.inf).min(axis=(1, 2))

    def tooth(self, n_flank: int = 24):
        """One tooth period as (R, psi): radii (mm) and angles (rad) from the tooth's centre line,
        running from the middle of the space before it (psi = -pi/z) to the middle of the next."""
        rr, ra, z = self.root_radius, self.tip_radius, self.teeth
        rform = self.form_radius() if not self._cuts_below_base() else self.base_radius
        lower = np.linspace(rr, max(rr, min(rform, ra)), n_flank // 2 + 1)[1:]
        upper = np.linspace(max(rform, rr), ra, n_flank + 1)[1:]
        R = np.unique(np.concatenate([lower, upper, [self.pitch_radius] if rr < self.pitch_radius < ra else []]))
        h = self._fillet_half_angle(R)
        inv_ok = R >= max(self.base_radius, rform) - 1e-12
        h = np.where(inv_ok, np.minimum(h, self.half_angle(np.maximum(R, self.base_radius))), h)
        if not np.all(np.isfinite(h)):  # above the fillet's reach and below the involute: not a real gear
            raise GearError("gear", "shift", "root fillet and involute do not meet; check shift and clearance")
        h = np.minimum(h, math.pi / z)
        h0 = h[0]
        space = math.pi / z
        root_a = np.linspace(-space, -h0, 6)[:-1] if h0 < space - 1e-12 else np.zeros(0)
        tip = np.linspace(-h[-1], h[-1], 6)[1:-1]
        Rs = np.concatenate([np.full(len(root_a), rr), R, np.full(len(tip), ra), R[::-1], np.full(len(root_a), rr)])
        ps = np.concatenate([root_a, -h, tip, h[::-1], -root_a[::-1]])
        return Rs, ps

    def outline(self, phase: float = 0.0, center=(0.0, 0.0), n_flank: int = 24) -> np.ndarray:
        """Closed outline polygon (n, 2) in mm, CCW, a tooth centred on angle ``phase`` (rad); last point != first."""
        R, p = self.tooth(n_flank)
        R, p = R[:-1], p[:-1]  # the period's end is the next period's start
        k = np.arange(self.teeth)[:, None] * (2 * math.pi / self.teeth)
        ang = (p[None, :] + k).ravel() + phase
        Rr = np.tile(R, self.teeth)
        return np.stack([center[0] + Rr * np.cos(ang), center[1] + Rr * np.sin(ang)], -1)


def center_distance(m: float, z1: int, z2: int) -> float:
    """Centre distance of an S0 pair (shifts x2 = -x1) of external gears: m (z1 + z2) / 2, mm."""
    return m * (z1 + z2) / 2


def pair_shifts(z1: int, z2: int, alpha: float = PRESSURE_ANGLE) -> tuple[float, float]:
    """Shift coefficients (x1, x2) with x1 + x2 = 0, so the centre distance stays m (z1 + z2) / 2:
    the small gear gets the shift that avoids its undercut, the big one the opposite. GearError
    when z1 + z2 < 2 z_min (then the big gear would undercut in turn)."""
    zmin = min_teeth_without_undercut(alpha)
    if z1 + z2 < 2 * zmin and min(z1, z2) < zmin:
        raise GearError(f"{z1}/{z2} teeth", "teeth", f"fewer than {2 * zmin} teeth together: one of the pair would undercut")
    x1 = undercut_shift(z1, alpha) - undercut_shift(z2, alpha)
    return x1, -x1


def contact_ratio(g1: SpurGear, g2: SpurGear) -> float:
    """Transverse contact ratio of an S0 pair at centre distance m (z1 + z2) / 2."""
    a = center_distance(g1.module, g1.teeth, g2.teeth)
    alpha = g1.pressure_angle
    act = (math.sqrt(g1.tip_radius ** 2 - g1.base_radius ** 2) + math.sqrt(g2.tip_radius ** 2 - g2.base_radius ** 2)
           - a * math.sin(alpha))
    return act / (math.pi * g1.module * math.cos(alpha))


def teeth_for_ratio(ratio, distance: float, module: float | None = None, min_teeth: int = 17,
                    min_module: float = MIN_MODULE) -> tuple[int, int, float]:
    """Integer teeth (z1, z2) with z2 / z1 = |ratio| exactly (ratio = omega1 / omega2 up to sign)
    and a module m with m (z1 + z2) / 2 = distance.

    ``module`` None: the smallest multiple k of the reduced ratio with both gears >= min_teeth,
    and m = 2 distance / (z1 + z2) (GearError if that is under min_module). ``module`` given: the
    distance must be m k (p + q) / 2 for an integer k (GearError naming the nearest distance otherwise).
    """
    q = Fraction(ratio).limit_denominator(10_000) if not isinstance(ratio, Fraction) else ratio
    q = abs(q)
    if q == 0:
        raise GearError("ratio", "ratio", "must be non-zero")
    p1, p2 = q.denominator, q.numerator  # z2 / z1 = q  ->  z1 = k * den, z2 = k * num
    if module is None:
        k = max(1, math.ceil(min_teeth / min(p1, p2)))
        m = 2 * distance / (k * (p1 + p2))
        if m < min_module:
            raise GearError(f"ratio {q}", "module", f"at distance {distance:g} mm the module would be {m:.3g} mm "
                                                     f"(< {min_module:g} mm) with {k * p1}/{k * p2} teeth")
        return k * p1, k * p2, m
    kf = 2 * distance / (module * (p1 + p2))
    k = round(kf)
    if abs(kf - k) > 1e-9 * max(1.0, kf) or k < 1 or min(k * p1, k * p2) < min_teeth:
        kk = max(k, math.ceil(min_teeth / min(p1, p2)))
        raise GearError(f"ratio {q}", "distance",
                        f"{distance:g} mm is not m k (p + q) / 2 for module {module:g}: nearest is "
                        f"{module * kk * (p1 + p2) / 2:g} mm ({kk * p1}/{kk * p2} teeth)")
    return k * p1, k * p2, module


def idler_position(c1, r1: float, c2, r2: float, r3: float, side: int = 1) -> np.ndarray:
    """Centre (2,) of an idler of pitch radius r3 tangent to the pitch circles (c1, r1) and (c2, r2),
    on the left (side=+1) or right (-1) of c1 -> c2. GearError when the triangle cannot close."""
    c1, c2 = np.asarray(c1, float)[:2], np.asarray(c2, float)[:2]
    d = float(np.hypot(*(c2 - c1)))
    a, b = r1 + r3, r2 + r3
    if not (abs(a - b) < d < a + b):
        raise GearError("idler", "radius", f"an idler of radius {r3:g} mm cannot touch both pitch circles "
                                           f"(distance {d:g} mm, {a:g} + {b:g})")
    x = (d * d + a * a - b * b) / (2 * d)
    y = math.sqrt(max(a * a - x * x, 0.0))
    e = (c2 - c1) / d
    n = np.array([-e[1], e[0]])
    return c1 + x * e + side * y * n


def idler_teeth(c1, z1: int, c2, z2: int, module: float, min_teeth: int = 17, clearance: float = 1.0) -> int:
    """Fewest idler teeth (>= min_teeth) for gears z1 at c1 and z2 at c2 (mm): the idler's pitch
    circle touches both; the two outer gears' tip circles keep ``clearance`` (mm), else GearError."""
    c1, c2 = np.asarray(c1, float)[:2], np.asarray(c2, float)[:2]
    d = float(np.hypot(*(c2 - c1)))
    r1, r2 = module * z1 / 2, module * z2 / 2
    if d < r1 + r2 + 2 * module + clearance:
        raise GearError("idler", "distance", f"the two gears' tips overlap ({d:g} mm < "
                                             f"{r1 + r2 + 2 * module + clearance:g} mm): an idler cannot separate them")
    z3 = max(min_teeth, math.floor((d - r1 - r2) / module) + 1)  # 2 r3 > d - r1 - r2 strictly
    while not abs((r1 - r2)) < d < r1 + r2 + module * z3:
        z3 += 1
    return z3
