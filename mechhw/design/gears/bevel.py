"""Straight bevel pairs: gears on intersecting axes, for trains whose axes are not parallel (Sec. 6.1).

The two pitch cones share their apex and roll on a common generator. For a shaft angle S
between the axes (each pointing from the apex towards its gear) and z1, z2 teeth of module m
at the large end:

* pitch cone angles d1 + d2 = S, with tan d1 = sin S / (z2 / z1 + cos S);
* pitch radii at the large end r_i = m z_i / 2, cone distance R = r_i / sin d_i;
* angular velocities about those axes w2 = -w1 z1 / z2 (the Phase connection's ratio);
* teeth at the large end are those of the back cone's equivalent spur gear (Tredgold):
  z_v = z / cos d, pitch radius r / cos d.

Lengths mm, angles rad.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mechhw.design.gears.involute import PRESSURE_ANGLE, SpurGear
from mechhw.errors import GearError


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float).ravel()
    n = float(np.linalg.norm(v))
    if v.shape != (3,) or not n > 0:
        raise GearError("bevel pair", "axis", "an axis must be a non-zero 3-vector")
    return v / n


@dataclasses.dataclass(frozen=True)
class BevelPair:
    """A straight bevel pair placed in space. apex (3,) mm; axes (3,) unit, from the apex to each gear."""

    module: float
    teeth: tuple[int, int]
    apex: np.ndarray
    axes: tuple[np.ndarray, np.ndarray]
    face_width: float | None = None
    pressure_angle: float = PRESSURE_ANGLE

    def __post_init__(self):
        z1, z2 = self.teeth
        if min(z1, z2) < 3 or not self.module > 0:
            raise GearError("bevel pair", "teeth", "needs integer teeth >= 3 and a module > 0")
        s = self.shaft_angle
        if not 1e-6 < s < math.pi - 1e-6:
            raise GearError("bevel pair", "axis", f"shaft angle {math.degrees(s):.3g} deg: the axes must cross at an angle")
        if self.face_width is not None and self.face_width > self.max_face_width:
            raise GearError("bevel pair", "face_width", f"{self.face_width:g} mm is over R/3 = {self.max_face_width:.3g} mm")

    @classmethod
    def from_axes(cls, c1, u1, c2, u2, z1: int, z2: int, module: float, face_width: float | None = None) -> "BevelPair":
        """The pair for gears whose axes pass through c1 along u1 and c2 along u2 (mm); the axes
        must intersect (GearError otherwise). Each axis is oriented from the apex towards its gear centre."""
        c1, c2, u1, u2 = np.asarray(c1, float), np.asarray(c2, float), _unit(u1), _unit(u2)
        w = c1 - c2
        a, b, c = u1 @ u1, u1 @ u2, u2 @ u2
        den = a * c - b * b
        if den < 1e-12:
            raise GearError("bevel pair", "axis", "the axes are parallel: use spur gears")
        t1 = (b * (u2 @ w) - c * (u1 @ w)) / den
        t2 = (a * (u2 @ w) - b * (u1 @ w)) / den
        p1, p2 = c1 + t1 * u1, c2 + t2 * u2
        gap = float(np.linalg.norm(p1 - p2))
        if gap > 1e-6 * max(1.0, float(np.linalg.norm(w))):
            raise GearError("bevel pair", "axis", f"the axes do not intersect (they pass {gap:.3g} mm apart)")
        apex = 0.5 * (p1 + p2)
        u1 = u1 if (c1 - apex) @ u1 >= 0 else -u1
        u2 = u2 if (c2 - apex) @ u2 >= 0 else -u2
        return cls(module, (int(z1), int(z2)), apex, (u1, u2), face_width)

    @property
    def shaft_angle(self) -> float:
        return float(np.arccos(np.clip(self.axes[0] @ self.axes[1], -1.0, 1.0)))

    @property
    def cone_angles(self) -> tuple[float, float]:
        """Pitch cone half-angles (d1, d2), rad."""
        z1, z2 = self.teeth
        s = self.shaft_angle
        d1 = math.atan2(math.sin(s), z2 / z1 + math.cos(s))
        return d1, s - d1

    @property
    def pitch_radii(self) -> tuple[float, float]:
        return self.module * self.teeth[0] / 2, self.module * self.teeth[1] / 2

    @property
    def cone_distance(self) -> float:
        return self.pitch_radii[0] / math.sin(self.cone_angles[0])

    @property
    def max_face_width(self) -> float:
        return self.cone_distance / 3

    @property
    def ratio(self) -> float:
        """omega2 / omega1 about the axes as oriented: -z1 / z2."""
        return -self.teeth[0] / self.teeth[1]

    def pitch_circle_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (3,) of the two pitch circles at the large end (on each axis, R cos d_i from the apex), mm."""
        R = self.cone_distance
        return tuple(self.apex + u * R * math.cos(d) for u, d in zip(self.axes, self.cone_angles))

    def contact_generator(self) -> np.ndarray:
        """Unit direction (3,) from the apex of the line where the pitch cones touch."""
        u1, u2 = self.axes
        n = u2 - (u2 @ u1) * u1
        n /= np.linalg.norm(n)
        d1 = self.cone_angles[0]
        return math.cos(d1) * u1 + math.sin(d1) * n

    def virtual_teeth(self) -> tuple[float, float]:
        """Tredgold's equivalent spur tooth counts z / cos d (not rounded)."""
        return tuple(z / math.cos(d) for z, d in zip(self.teeth, self.cone_angles))

    def back_cone_gear(self, i: int, backlash: float = 0.15) -> SpurGear:
        """The equivalent spur gear whose teeth gear ``i`` (0 or 1) has at its large end."""
        zv = self.virtual_teeth()[i]
        return SpurGear(self.module, max(3, round(zv)), self.pressure_angle, 0.0, backlash)
