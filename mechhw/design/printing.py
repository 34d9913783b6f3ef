"""Print profile: the clearances and sizes that make printed parts fit and move (paper Sec. 6.4).

Every length is in millimetres. The defaults suit a desktop FDM printer with a 0.4 mm
nozzle and 0.2 mm layers printing PLA or PETG; ``docs/print-profile.md`` explains each
field and how to tune it. The file format (TOML) is read by
``mechhw.files.print_profile``. This module is pure Python (no numpy).
"""

from __future__ import annotations

import dataclasses
import math

#: field -> one line of documentation (units in the text); the order is the file's order.
FIELD_DOCS: dict[str, str] = {
    "nozzle": "nozzle diameter, mm (the narrowest printable line)",
    "layer_height": "print layer height, mm",
    "min_wall": "thinnest wall a part may have, mm; thinner parts are listed as warnings",
    "pin_diameter": "diameter of the pins joining links, mm",
    "pin_clearance": "radial gap between a pin and the hole it turns in, mm",
    "shaft_diameter": "diameter of the shafts held by support walls, mm",
    "shaft_clearance": "radial gap between a shaft and its bearing hole in a wall, mm",
    "cap_fit": "radial allowance of the bore of a pin's cap, mm (0: nominal size, a friction fit on FDM)",
    "link_thickness": "thickness of links and plates, mm",
    "link_margin": "material left around a pin hole in a link, radial, mm",
    "head_height": "height of a pin's head and of its cap, mm",
    "head_margin": "how far a head or cap reaches past the hole's edge, radial, mm",
    "axial_clearance": "gap along a pin between a head or cap and the part it holds, mm",
    "layer_gap": "gap between neighbouring layers of the mechanism, mm",
    "min_module": "smallest gear module the printer makes with usable teeth, mm",
    "backlash": "gear backlash, arc length on the pitch circle, mm",
    "tip_clearance": "gear root clearance, as a multiple of the module",
    "arc_tolerance": "largest distance between a true circle and its printed polygon, mm",
}


@dataclasses.dataclass(frozen=True)
class PrintProfile:
    """Clearances, sizes and tolerances of one printer + material (all lengths mm)."""

    name: str = "fdm-0.4"
    nozzle: float = 0.4
    layer_height: float = 0.2
    min_wall: float = 0.8  # two nozzle lines
    pin_diameter: float = 3.0
    pin_clearance: float = 0.2
    shaft_diameter: float = 4.0
    shaft_clearance: float = 0.2
    cap_fit: float = 0.0
    link_thickness: float = 3.0
    link_margin: float = 2.5
    head_height: float = 0.8  # four 0.2 mm layers
    head_margin: float = 1.2
    axial_clearance: float = 0.2
    layer_gap: float = 1.2  # room for a head or cap (0.8) with axial clearance on both sides
    min_module: float = 1.0
    backlash: float = 0.15
    tip_clearance: float = 0.25
    arc_tolerance: float = 0.01

    @property
    def pin_hole_radius(self) -> float:
        """Radius of the hole a pin turns in, mm."""
        return self.pin_diameter / 2 + self.pin_clearance

    @property
    def bearing_radius(self) -> float:
        """Radius of a shaft's bearing hole in a wall, mm."""
        return self.shaft_diameter / 2 + self.shaft_clearance

    @property
    def link_radius(self) -> float:
        """Outer radius of a link's rounded end around a pin, mm."""
        return self.pin_hole_radius + self.link_margin

    @property
    def head_radius(self) -> float:
        """Radius of a pin's retaining head and cap, mm."""
        return self.pin_hole_radius + self.head_margin

    def problems(self) -> list[tuple[str, str]]:
        """Every inconsistency as (field, message); empty when the profile can be used."""
        out: list[tuple[str, str]] = []
        for f in FIELD_DOCS:
            v = getattr(self, f)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            zero_ok = f in ("cap_fit", "backlash")
            if not ok or v < 0 or (v == 0 and not zero_ok):
                out.append((f, f"must be a {'non-negative' if zero_ok else 'positive'} finite number, got {v!r}"))
        if out:
            return out
        if self.min_wall < self.nozzle:
            out.append(("min_wall", f"{self.min_wall} mm is thinner than the nozzle ({self.nozzle} mm)"))
        if self.layer_height > self.nozzle:
            out.append(("layer_height", f"{self.layer_height} mm is more than the nozzle diameter ({self.nozzle} mm)"))
        if self.head_height + 2 * self.axial_clearance > self.layer_gap + 1e-9:
            out.append(("layer_gap", f"{self.layer_gap} mm has no room for a head ({self.head_height} mm) "
                                     f"with axial clearance {self.axial_clearance} mm on both sides"))
        if self.cap_fit >= self.pin_clearance:
            out.append(("cap_fit", f"{self.cap_fit} mm must be smaller than pin_clearance ({self.pin_clearance} mm), "
                                   "or the cap would turn as freely as the links"))
        if self.arc_tolerance > self.pin_clearance / 4:
            out.append(("arc_tolerance", f"{self.arc_tolerance} mm is too coarse for pin_clearance "
                                         f"{self.pin_clearance} mm (at most a quarter of it)"))
        if self.min_module < 0.5:
            out.append(("min_module", f"{self.min_module} mm: teeth that small do not print on FDM"))
        return out


DEFAULT_PROFILE = PrintProfile()


def circle_segments(radius: float, tolerance: float) -> int:
    """Sides of a regular polygon within ``tolerance`` (mm) of a circle of ``radius`` (mm).

    The sagitta of one side is ``r (1 - cos(pi/n))``; the count is a multiple of 4 (>= 8)
    so that the polygon is symmetric about both axes.
    """
    if radius <= tolerance:
        return 8
    n = math.ceil(math.pi / math.acos(1.0 - tolerance / radius))
    return max(8, 4 * math.ceil(n / 4))
