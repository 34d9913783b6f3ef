"""`mechhw design`: a character file in; design.toml, design.json, design.png and cycle.gif out.

The character is read (``files.character``), every actuation's mechanism designed, the gear
train built and the whole character assembled and simulated (``design.drivetrain``); then the
four files are written at once (all or nothing): a bad file or a design that fails leaves no
output behind.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from mechhw.design import mechanisms as mech
from mechhw.design.fit import curve_distance
from mechhw.files.atomic import write_all
from mechhw.files.character import load_character

__all__ = ["design_file", "design_json", "STEPS"]

STEPS = 360  # phases of the checked cycle and of the pictures


def _curve_entry(cd, tr, j: int, trace_timed) -> dict:
    x = tr.markers[:, j, :2]
    d = curve_distance(cd.actuation.curve, x)
    mt = mech.get(cd.type)
    e = {"name": cd.actuation.name, "point": str(cd.actuation.marker), "attach": str(cd.actuation.attach),
         "parts": [cd.chain.a, cd.chain.b], "type": cd.type, "parameters": mt.as_dict(cd.params),
         "placement": {"scale": cd.similarity.scale, "angle_deg": float(np.degrees(cd.similarity.angle)),
                       "translation_mm": [float(v) for v in cd.similarity.t]},
         "teeth": [int(z) for z in cd.teeth], "layer": cd.layer,
         "rms_mm": float(np.sqrt((d ** 2).mean())), "max_mm": float(d.max()),
         "rms_before_snap_mm": float(cd.rms_before_snap), "snap_cost_mm": float(cd.rms - cd.rms_before_snap),
         "span_mm": float(np.max(np.ptp(cd.actuation.curve, axis=0))),
         "candidates_in_gearbox": cd.candidates, "design_seconds": float(cd.seconds),
         "bounding_box_mm": [float(v) for v in cd.extent],
         "gearbox": {"center": [float(v) for v in cd.gearbox.center], "size": [float(v) for v in cd.gearbox.size]},
         "timed": cd.actuation.timed}
    if cd.actuation.timed:
        xt = trace_timed(j, np.mod(cd.actuation.phases, 1.0))
        e["timed_rms_mm"] = float(np.sqrt(((xt - cd.actuation.curve) ** 2).sum(1).mean()))
        e["timing_profile"] = {"input": [float(v) for v in cd.profile.samples[0]],
                               "output": [float(v) for v in cd.profile.samples[1]], "phase0_rev": cd.phase0}
    return e


def design_json(des, tr, trace_timed, total_seconds: float) -> dict:
    """The design.json content: per curve its mechanism and errors, every gear, Table-1 statistics."""
    asm = des.assembly
    curves = [_curve_entry(cd, tr, j, trace_timed) for j, cd in enumerate(des.curves)]
    boxes = np.array([cd.extent for cd in des.curves])
    return {
        "format": 1,
        "kind": "mechhw character design",
        "character": des.character.name,
        "source": des.character.source,
        "units": {"length": "mm", "angle": "deg unless *_rad", "phase": "rev", "omega": "rev per input rev"},
        "errors_are": f"distance from each target point to the marker's simulated path ({STEPS} phases): rms and max",
        "curves": curves,
        "gears": des.gears,
        "statistics": {"driving_mechanisms": len(des.curves), "components": len(asm.components),
                       "connections": len(asm.all_connections()), "gears": len(des.gears),
                       "drivers": len(asm.drivers())},
        "mechanism_bounding_box_mm": [float(v) for v in np.concatenate([boxes[:, :2].min(0), boxes[:, 2:].max(0)])],
        "input": {"position": [float(v) for v in des.character.input], "gear": "input"},
        "timings_s": {**{k: float(v) for k, v in des.seconds.items()}, "total": total_seconds},
    }


def design_file(path, out, db_path=None, progress: bool = True, time_limit: float | None = None):
    """Read the character ``path``, design it, write DIR/design.toml, design.json, design.png, cycle.gif.

    ``time_limit`` (s per curve) overrides the file's ``[synthesis] time_limit``.
    Returns (Design, design.json dict, written paths)."""
    from mechhw.design.drivetrain import design
    from mechhw.design.solver import simulate
    from mechhw.files import database as dbfile
    from mechhw.files.assembly import dump_assembly
    from mechhw.progress import bar
    from mechhw.render.design import cycle_gif, design_png

    t0 = time.perf_counter()
    ch = load_character(path)
    if time_limit is not None:
        ch.time_limit = float(time_limit)
    db = dbfile.load_database(db_path) if db_path else dbfile.default_database()
    total = len(ch.actuations) + 2
    if progress:
        with bar(total, f"design {ch.name}") as b:
            des = design(ch, db, progress=lambda done, tot, msg: b.update(1, msg))
    else:
        des = design(ch, db)
    asm = des.assembly
    tr = simulate(asm, steps=STEPS)

    def trace_timed(j, phases):
        order = np.argsort(phases, kind="stable")
        x = np.empty((len(phases), 2))
        x[order] = simulate(asm, phases[order]).markers[:, j, :2]
        return x

    info = design_json(des, tr, trace_timed, time.perf_counter() - t0)
    out = Path(out)
    files = {out / "design.toml": dump_assembly(asm).encode(),
             out / "design.json": (json.dumps(info, indent=1) + "\n").encode(),
             out / "design.png": design_png(des, tr),
             out / "cycle.gif": cycle_gif(des, tr)}
    write_all(files)
    info["timings_s"]["total"] = time.perf_counter() - t0
    return des, info, list(files)
