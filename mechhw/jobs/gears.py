"""`mechhw gears noncircular`: a phase-profile CSV in; pitch.csv, gears.svg and gears.json out.
`mechhw gears flatten`: a design and a device in; the torque-flattening pair and the new design out.

Everything is computed in memory first and written in one atomic step, so a profile that
is not strictly increasing or a tooth count that does not fit leaves nothing behind.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from mechhw.design.gears import flatten as flatten_mod
from mechhw.design.gears.noncircular import DEFAULT_MODULE, NoncircularPair, PairGeometry
from mechhw.errors import InputError, ProfileError
from mechhw.files.atomic import write_all
from mechhw.files.gears import PITCH_ROWS, gears_json, gears_svg, pitch_csv
from mechhw.files.profile import load_profile

__all__ = ["FlattenJobResult", "NoncircularResult", "flatten", "noncircular", "noncircular_info"]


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


# ----- mechhw gears flatten -------------------------------------------------------------------
FLATTEN_DISTANCE = 48.0  # mm: two ~32-tooth gears of module 1.5 at the identity profile


@dataclasses.dataclass
class FlattenJobResult:
    """What `mechhw gears flatten` computed and wrote (torques N m at the motor)."""

    result: "flatten_mod.FlattenResult"
    pair: NoncircularPair
    teeth: int
    module: float
    rpm: float
    available_Nm: float
    assembly: object  # the flattened Assembly, as written to design.toml
    load: "flatten_mod.CrankLoad"  # the crank's dynamics with the crank gear on it
    info: dict
    files: list[Path]

    def claimed_torque(self, u) -> np.ndarray:
        """Motor torque (K,) N m the optimiser predicts at motor phases u (K,) rev."""
        prof = self.result.profile
        u = np.asarray(u, float)
        return self.load.motor_torque(prof(u), prof.derivative(u), prof.derivative(u, 2), self.result.rps)

    def summary(self) -> str:
        r = self.result
        cut = 100.0 * (1.0 - r.peak_after / r.peak_before) if r.peak_before > 0 else 0.0
        return (f"peak motor torque {r.peak_before:.4g} -> {r.peak_after:.4g} N m ({cut:.1f} % lower), "
                f"RMS {r.rms_before:.4g} -> {r.rms_after:.4g} N m at {self.rpm:g} rpm (the motor gives "
                f"{self.available_Nm:.4g} N m there); pair: {self.teeth} teeth of module {self.module:.4g} mm at "
                f"{self.pair.distance:g} mm; wrote " + ", ".join(str(f) for f in self.files))


def _load_of(assembly, drv, friction: float):
    from mechhw.design.dynamics import generalized
    from mechhw.design.solver import simulate

    traj = simulate(assembly, steps=360)
    M, dM, G = generalized(traj)
    return traj, flatten_mod.crank_load(traj.phases, M, dM, G, drv.ratio, friction)


def flatten(design, device, rpm: float | None = None, distance: float | None = None, module: float | None = None,
            knots: int = 16, out="out") -> FlattenJobResult:
    """Design the non-circular pair between the motor of ``device`` and the input crank of
    ``design`` (assembly TOML) that minimises the peak motor torque at ``rpm`` (crank average,
    = motor speed); write DIR/flatten.json, DIR/design.toml, DIR/pitch.csv, DIR/gears.svg,
    DIR/gears.json (all or nothing)."""
    from mechhw.design.schedule import MotorTooWeak
    from mechhw.errors import GearError
    from mechhw.files.assembly import dump_assembly, load_assembly
    from mechhw.files.device import load_device_config
    from mechhw.jobs.drive import motor_limits

    asm = load_assembly(design)
    cfg = load_device_config(device)
    limits = motor_limits(cfg)
    rpm = float(rpm) if rpm is not None else min(30.0, cfg.max_rpm)
    if not (math.isfinite(rpm) and rpm > 0):
        raise InputError("<command line>", "--rpm", f"must be > 0, got {rpm!r}")
    if rpm > cfg.max_rpm:
        raise InputError(cfg.source, "max_rpm", f"--rpm {rpm:g} is above the device's max_rpm {cfg.max_rpm:g}")
    A = FLATTEN_DISTANCE if distance is None else float(distance)
    m = DEFAULT_MODULE if module is None else float(module)
    for name, v in (("--distance", A), ("--module", m)):
        if not (math.isfinite(v) and v > 0):
            raise InputError("<command line>", name, f"must be > 0 mm, got {v!r}")
    try:
        flatten_mod.printable_limits(A, m)
    except ProfileError as e:
        raise InputError("<command line>", "--distance", e.message) from None
    if not (isinstance(knots, int) and 4 <= knots <= 200):
        raise InputError("<command line>", "--knots", f"must be an integer in 4..200, got {knots!r}")
    rps = rpm / 60.0

    if len(asm.drivers()) != 1:
        raise InputError(design, "connections", f"needs exactly one driver connection, has {len(asm.drivers())}")
    traj, load = _load_of(asm, asm.drivers()[0], limits.friction_Nm)
    drv, axis = flatten_mod.crank_axis(asm, traj)
    z = float(min((c.position[2] + p[2] for c in asm.components for p in c.points.values()), default=0.0)
              - 2 * flatten_mod.GEAR_THICKNESS)
    before = load.motor_torque
    res = flatten_mod.flatten(load, rps, A, m, knots=knots)
    # the crank gear is part of the load: optimise again with it, then report with the final one
    pair = NoncircularPair(res.profile, A)

    def gears_of(pair):
        try:
            n, mm = pair.fit_teeth(module=m)
        except ProfileError as e:
            raise GearError("flatten pair", e.constraint, f"{e.where}: {e.message}") from None
        return (n, mm) + flatten_mod.pair_components(pair, n, mm, axis, z)

    n, mm, motor, crank, unbalance = gears_of(pair)
    _, load2 = _load_of(flatten_mod.with_crank_gear(asm, drv, crank), drv, limits.friction_Nm)
    res = flatten_mod.flatten(load2, rps, A, m, knots=knots, start=res.knots)
    pair = NoncircularPair(res.profile, A)
    n, mm, motor, crank, unbalance = gears_of(pair)
    _, load3 = _load_of(flatten_mod.with_crank_gear(asm, drv, crank), drv, limits.friction_Nm)
    u = res.u  # the torque after: through the final crank gear; before: the design as given
    F, d1, d2, _ = flatten_mod.SplineBasis(knots, u).jet(res.knots)
    res = dataclasses.replace(res, torque_before=before(u, np.ones_like(u), np.zeros_like(u), rps),
                              torque_after=load3.motor_torque(F, d1, d2, rps))
    available = float(limits.torque_at(rps))
    if res.peak_after > available:
        k = int(np.argmax(np.abs(res.torque_after)))
        e = MotorTooWeak(float(F[k] % 1.0), res.peak_after, available)
        e.args = (f"{cfg.name} is too weak for {Path(design).name} at {rpm:g} rpm even through the flattening "
                  f"pair: the peak torque {res.peak_before:.3g} N m falls to {res.peak_after:.3g} N m (at crank phase "
                  f"{e.phase:.3f} rev), the motor gives {available:.3g} N m at that speed",)
        raise e
    new = flatten_mod.insert_pair(asm, drv, motor, crank, res.profile)
    geo = pair.geometry()
    info = noncircular_info(pair, n, mm, geo, design)
    uu = np.arange(PITCH_ROWS) / PITCH_ROWS
    r1, r2 = pair.radii(uu)
    o1, o2 = flatten_mod.physical_outlines(pair, n, mm)
    pitch = [flatten_mod._mirror(pair.pitch_curve(k, np.linspace(0, 1, 721)[:-1])) for k in (1, 2)]
    summary = {
        "format": 1, "design": str(design), "device": str(device), "rpm": rpm, "distance_mm": A,
        "teeth": int(n), "module_mm": round(mm, 9), "knots": knots,
        "torque_before_Nm": {"peak": round(res.peak_before, 9), "rms": round(res.rms_before, 9)},
        "torque_after_Nm": {"peak": round(res.peak_after, 9), "rms": round(res.rms_after, 9)},
        "torque_available_Nm": round(available, 9),
        "speed_ratio_range": [round(float(d1.min()), 6), round(float(d1.max()), 6)],
        "motor_gear_unbalance_Nm": round(unbalance, 9),
        "motor_direction": "the printed motor gear turns opposite to the crank",
        "optimizer": {"success": res.success, "message": res.message, "iterations": res.iterations},
        "series": {"motor_phase": [round(float(x), 6) for x in u],
                   "torque_before_Nm": [round(float(x), 9) for x in res.torque_before],
                   "torque_after_Nm": [round(float(x), 9) for x in res.torque_after]},
    }
    outd = Path(out)
    files = {
        outd / "flatten.json": gears_json(summary).encode(),
        outd / "design.toml": dump_assembly(new).encode(),
        outd / "pitch.csv": pitch_csv(uu, r1, res.profile(uu), r2).encode(),
        outd / "gears.svg": gears_svg(o1, o2, (A, 0.0), *pitch, title=f"torque-flattening pair, {n} teeth, module "
                                      f"{mm:.4g} mm, phase 0 (motor gear left, turning clockwise)").encode(),
        outd / "gears.json": gears_json(info).encode(),
    }
    return FlattenJobResult(res, pair, n, mm, rpm, available, new, load3, summary, write_all(files))
