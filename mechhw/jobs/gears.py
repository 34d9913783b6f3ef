"""`mechhw gears noncircular`: a phase-profile CSV in; pitch.csv, gears.svg and gears.json out.

Everything is computed in memory first and written in one atomic step, so a profile that
is not strictly increasing or a tooth count that does not fit leaves nothing behind.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from mechhw.design.gears.noncircular import NoncircularPair, PairGeometry
from mechhw.errors import InputError, ProfileError
from mechhw.files.atomic import write_all
from mechhw.files.gears import PITCH_ROWS, gears_json, gears_svg, pitch_csv
from mechhw.files.profile import load_profile

__all__ = ["NoncircularResult", "noncircular", "noncircular_info"]


@dataclasses.dataclass
class NoncircularResult:
    """What `mechhw gears noncircular` computed and wrote."""

    pair: NoncircularPair
    teeth: int
    module: float
    geometry: PairGeometry
    files: list[Path]

    def summary(self) -> str:
        g = self.geometry
        return (f"{self.teeth} teeth of module {self.module:.4g} mm on pitch curves {g.arc_length[0]:.2f} mm long; "
                f"radius of curvature >= {g.min_convex_radius[0]:.3g} / {g.min_convex_radius[1]:.3g} mm, "
                f"pressure angle {g.pressure_angle[0]:.1f} .. {g.pressure_angle[1]:.1f} deg, "
                f"concave: {'yes' if any(g.concave) else 'no'}; wrote " + ", ".join(str(f) for f in self.files))


def noncircular_info(pair: NoncircularPair, teeth: int, module: float, geometry: PairGeometry, source="") -> dict:
    """The gears.json content (lengths mm, phases rev, angles deg)."""
    g = geometry

    def fin(v):
        return None if v is None or not math.isfinite(v) else round(float(v), 6)

    return {
        "format": 1,
        "profile": str(source),
        "distance_mm": pair.distance,
        "teeth": int(teeth),
        "module_mm": round(module, 9),
        "pressure_angle_nominal_deg": round(math.degrees(pair.pressure_angle), 6),
        "arc_length_mm": [round(x, 6) for x in g.arc_length],
        "pitch_radius_mm": {"gear1": [round(x, 6) for x in g.radius_range[0]],
                            "gear2": [round(x, 6) for x in g.radius_range[1]]},
        "min_radius_of_curvature_mm": {
            f"gear{k + 1}": {"convex": fin(g.min_convex_radius[k]), "concave": fin(g.min_concave_radius[k])} for k in (0, 1)},
        "pressure_angle_deg": [round(g.pressure_angle[0], 6), round(g.pressure_angle[1], 6)],
        "concave": {"gear1": g.concave[0], "gear2": g.concave[1]},
    }


def noncircular(profile, distance: float, teeth: int | None = None, module: float | None = None,
                out="out") -> NoncircularResult:
    """Design the non-circular pair of ``profile`` (CSV path) at centre distance ``distance`` (mm)
    and write DIR/pitch.csv, DIR/gears.svg, DIR/gears.json (all or nothing)."""
    prof = load_profile(profile)
    if not (isinstance(distance, (int, float)) and math.isfinite(distance) and distance > 0):
        raise InputError("<command line>", "--distance", f"must be a centre distance > 0 mm, got {distance!r}")
    pair = NoncircularPair(prof, float(distance))
    try:
        n, m = pair.fit_teeth(teeth, module)
    except ProfileError as e:
        field = "--module" if module is not None and teeth is None else "--teeth"
        what = "" if e.where.startswith("--") else f"{e.where}: {e.constraint}: "
        raise InputError(profile, field, what + e.message) from None
    geo = pair.geometry()
    u = np.arange(PITCH_ROWS) / PITCH_ROWS
    r1, r2 = pair.radii(u)
    o1, o2 = pair.outlines(n, m)
    pitch = [pair.pitch_curve(k, np.linspace(0, 1, 721)[:-1]) for k in (1, 2)]
    outd = Path(out)
    files = {
        outd / "pitch.csv": pitch_csv(u, r1, prof(u), r2).encode(),
        outd / "gears.svg": gears_svg(o1, o2, (pair.distance, 0.0), *pitch,
                                      title=f"non-circular pair, {n} teeth, module {m:.4g} mm, phase 0").encode(),
        outd / "gears.json": gears_json(noncircular_info(pair, n, m, geo, profile)).encode(),
    }
    return NoncircularResult(pair, n, m, geo, write_all(files))
