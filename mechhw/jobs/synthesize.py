"""`mechhw synthesize`: a target curve file in; assembly.toml, result.json, match.png out.

The curve is read (CSV or SVG, ``files.target``), matched against the motion database,
the best matches optimized (``design.synthesis``), and the three files written at once
(all or nothing).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from mechhw.design import mechanisms as mech
from mechhw.design.synthesis import Candidate, SynthesisResult, synthesize
from mechhw.errors import AssemblyError, InputError
from mechhw.files import database as dbfile
from mechhw.files.atomic import write_all
from mechhw.files.target import load_target

__all__ = ["result_json", "synthesize_file"]


def result_json(res: SynthesisResult, target, db, total_seconds: float) -> dict:
    """The result.json content: best type, parameters, errors (mm), timings (s), alternatives."""
    span = float(np.max(np.ptp(np.asarray(target.points), axis=0)))

    def entry(c: Candidate) -> dict:
        mt = mech.get(c.type)
        r = c.result
        p = r.params if r else c.match.params
        sim = r.similarity if r else c.match.similarity
        e = {"type": c.type, "parameters": mt.as_dict(p), "metric_distance": float(c.match.distance),
             "database_index": int(c.match.index),
             "placement": {"scale": float(sim.scale), "angle_deg": float(np.degrees(np.arctan2(sim.R[1, 0], sim.R[0, 0]))),
                           "translation_mm": [float(v) for v in sim.t]},
             "seed_rms_mm": c.seed_rms, "seed_max_mm": c.seed_max,
             "rms_mm": float(c.rms), "max_mm": float(c.max_error),
             "rms_per_span": float(c.rms / span), "max_per_span": float(c.max_error / span),
             "optimized": r is not None}
        if r is not None:
            e.update(phase_shift_rev=float(r.phase_shift), iterations=r.iterations, evaluations=r.evaluations,
                     optimize_seconds=float(r.seconds), objective_mm2=float(r.F), objective_start_mm2=float(r.F0))
        if c.error:
            e["error"] = c.error
        return e

    tinfo = {"file": str(target.source), "points": int(len(target.points)), "timing": bool(target.timing),
             "span_mm": span}
    if getattr(target, "path", None):
        tinfo["path"] = target.path
    return {
        "format": 1,
        "kind": "mechhw synthesis result",
        "units": {"length": "mm", "angle": "rad unless *_deg", "phase": "rev"},
        "target": tinfo,
        "errors_are": "distance from each target point to the closed traced curve (720 phases): rms and max",
        "best": entry(res.best),
        "timings_s": {"query": res.query_seconds, "optimization": res.optimize_seconds, "total": total_seconds},
        "alternatives": [entry(c) for c in res.candidates],
        "database": {"curves": len(db), "types": list(db.types), "radius": float(db.radius)},
    }


def _snap(res: SynthesisResult, module: float, time_limit: float) -> dict | None:
    """Snap the best geared result to teeth of ``module`` mm and re-optimize (its parameters and
    errors are replaced); the gear_snap entry of result.json, None for an ungeared result."""
    from mechhw.design.gears.geared_types import snap_cost
    from mechhw.errors import GearError

    c = res.best
    if c.result is None or mech.get(c.type).gear_ratio is None:
        return None
    r = c.result
    try:
        sc = snap_cost(c.type, r.params, r.similarity, res.target, module, time_limit=0.5 * time_limit)
    except GearError as e:
        raise GearError(c.type, e.constraint, f"--module {module:g}: {e.message}") from None
    r.params, r.rms, r.max_error = sc.params, sc.rms[2], sc.max_error[2]
    return {"module_mm": module, "teeth": list(sc.teeth),
            "rms_mm": dict(zip(("optimized", "snapped", "reoptimized"), sc.rms)),
            "max_mm": dict(zip(("optimized", "snapped", "reoptimized"), sc.max_error))}


def _type_names(types) -> list[str]:
    """--types entries (comma- or space-separated) as type names: a mechanism-type file
    (``*.toml``) stands for the type it defines, looked up in the database by that name."""
    from mechhw.files.mechanism_type import type_from_text
    from mechhw.files.toml import read_text

    out = []
    for entry in types:
        for t in (x.strip() for x in str(entry).split(",")):
            if t.endswith(".toml"):
                out.append(type_from_text(read_text(t), t).name)
            elif t:
                out.append(t)
    return out


DEFAULT_GEARBOX_SPANS = 4.0  # without --gearbox: candidates whose placed extent fits a square this many spans wide


def synthesize_file(path, out, types=None, top: int = 5, gearbox=None, db_path=None, refine: int | None = None,
                    time_limit: float = 8.0, method: str = "trf", timing: str = "pair", module: float | None = None):
    """Read the curve file ``path``, query + optimize, write assembly.toml, result.json and
    match.png into ``out`` (all or nothing). Returns (SynthesisResult, result dict, files).

    A timed curve (a ``phase`` column) with ``timing="pair"``: the mechanism is fitted untimed
    and a non-circular pair between a new input gear and its crank gives the timing (both in
    assembly.toml, the pair in result.json's ``timing_pair``); ``timing="linkage"``: the
    linkage itself is fitted to the timing (Eq. 2 with timing, up to a common shift).

    ``module`` (mm): a geared result's gears get teeth of this module; a negative ratio's shaft
    distance is snapped to one they mesh at and the rest re-optimized
    (``gears.geared_types.snap_cost``), the curve error before and after in result.json's
    ``gear_snap``."""
    from mechhw.design.solver import simulate
    from mechhw.design.sweep import sweep
    from mechhw.files.assembly import dump_assembly
    from mechhw.render.synthesis import match_png

    t0 = time.perf_counter()
    tgt = load_target(path)
    if top < 1:
        raise InputError("<command line>", "--top", f"must be >= 1, got {top}")
    if not time_limit > 0:
        raise InputError("<command line>", "--time-limit", f"must be > 0 s, got {time_limit}")
    if gearbox is not None and not all(np.isfinite(g) and g > 0 for g in gearbox):
        raise InputError("<command line>", "--gearbox", "W,H must be two positive numbers (mm)")
    default_box = gearbox is None
    if default_box:  # printable by default: database candidates within a few curve spans
        span = float(np.max(np.ptp(np.asarray(tgt.points, float), axis=0)))
        gearbox = (DEFAULT_GEARBOX_SPANS * span, DEFAULT_GEARBOX_SPANS * span)
    db = dbfile.load_database(db_path) if db_path else dbfile.default_database()
    if types:
        types = _type_names(types)
        try:
            db.select([mech.ALIASES.get(t, t) for t in types])
        except KeyError as e:
            raise InputError("<command line>", "--types", str(e.args[0])) from None
    if timing not in ("pair", "linkage"):
        raise InputError("<command line>", "--timing", f"must be pair or linkage, got {timing!r}")
    by_pair = tgt.timing and timing == "pair"
    res = synthesize(tgt.points, db, types=types, k=top, gearbox=gearbox, timing=tgt.timing and not by_pair,
                     phases=None if by_pair else tgt.phases, refine=refine, time_limit=time_limit, method=method)
    if not res.candidates:
        raise InputError(path, "", "no database mechanism fits" + (f" the gear box {gearbox[0]:g} x {gearbox[1]:g} mm"
                                                                   if gearbox else ""))
    if module is not None and not (np.isfinite(module) and module > 0):
        raise InputError("<command line>", "--module", f"must be > 0 mm, got {module!r}")
    snap_info = _snap(res, module, time_limit) if module is not None else None
    asm = res.assembly(0, module=module)
    asm.name = f"synthesized_{res.best.type}"
    written, pair_info = asm, None
    if by_pair:
        from mechhw.design.synthesis import timed_assembly
        from mechhw.errors import GearError

        try:
            written, tp = timed_assembly(res, tgt.phases, gear_module=module, recompute=snap_info is not None)
        except GearError as e:  # no printable pair gives this timing: fit the linkage to it instead
            pair_info = {"error": str(e), "fallback": "linkage fitted to the timing"}
            res = synthesize(tgt.points, db, types=types, k=top, gearbox=gearbox, timing=True, phases=tgt.phases,
                             refine=refine, time_limit=time_limit, method=method)
            snap_info = _snap(res, module, time_limit) if module is not None else None
            asm = written = res.assembly(0, module=module)
            asm.name = f"synthesized_{res.best.type}"
        else:
            written.name = f"synthesized_{res.best.type}_timed"
            phases = np.asarray(tgt.phases, float) % 1.0
            err = np.linalg.norm(simulate(written, phases).marker(mech.get(res.best.type).marker)[:, :2] - tgt.points,
                                 axis=1)
            pair_info = {"teeth": tp.teeth, "module_mm": tp.module, "distance_mm": tp.pair.distance,
                         "direction": tp.direction, "phi0_rev": tp.phi0, "t0_rev": tp.t0,
                         "profile": {"input": [float(x) for x in tp.profile.samples[0]],
                                     "output": [float(x) for x in tp.profile.samples[1]]},
                         "timed_rms_mm": float(np.sqrt(np.mean(err ** 2))), "timed_max_mm": float(err.max())}
    total = time.perf_counter() - t0
    info = result_json(res, tgt, db, total)
    if pair_info is not None:
        info["timing_pair"] = pair_info
    if snap_info is not None:
        info["gear_snap"] = snap_info
    info["gearbox_mm"] = {"size": [float(g) for g in gearbox], "default": default_box}
    try:
        tr = simulate(asm, np.zeros(1))
        box = sweep(simulate(asm, steps=360)).extent()
        info["mechanism_bbox_mm"] = {"min": [float(box[0]), float(box[1])], "max": [float(box[2]), float(box[3])],
                                     "size": [float(box[2] - box[0]), float(box[3] - box[1])]}
    except AssemblyError:  # the picture then shows the curves only
        tr = None
    out = Path(out)
    files = {out / "assembly.toml": dump_assembly(written).encode(),
             out / "result.json": (json.dumps(info, indent=1) + "\n").encode(),
             out / "match.png": match_png(res, tgt.points, asm, tr)}
    write_all(files)
    return res, info, list(files)
