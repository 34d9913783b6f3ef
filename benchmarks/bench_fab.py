"""Fabrication speed: solids and export of a 20-component assembly (paper Sec. 6.4).

Five copies of the bundled four-bar side by side (20 links, 20 pins, 20 caps: 60 parts)
are turned into solids by ``mechhw.fab.parts.build_parts`` (manifold3d direct), then every
file is produced (20 + 40 STLs, the 3MF, motion.csv at 72 phases, SVG and DXF). Baseline
in the same run: the same links built with trimesh's own primitives and booleans
(``trimesh.boolean``, engine manifold), as one would without going to manifold directly.
Peak memory: Python-side (tracemalloc; manifold's C++ heap is not seen there) and the
process's peak resident set. Writes the ``## Fabrication`` section of benchmarks/RESULTS.md.

    python benchmarks/bench_fab.py [--quick]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

from mechhw.design.assembly import Assembly, Component, Pin, PointRef
from mechhw.design.printing import PrintProfile
from mechhw.design.solver import simulate
from mechhw.fab.export import fabrication_files
from mechhw.fab.parts import build_parts
from mechhw.files.assembly import load_assembly

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import best_of, machine, write_section  # noqa: E402

HEADING = "## Fabrication"
ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"ground": 0, "crank": 1, "coupler": 2, "rocker": 3}
COPIES = 5
DX = 80.0  # mm between copies


def twenty_components():
    """The four-bar five times, DX apart: (assembly, layers, component names, states (72, 20, 6))."""
    base = load_assembly(ROOT / "mechhw" / "examples" / "fourbar.toml")
    tr = simulate(base, steps=72)
    comps, conns, layers, states = [], [], {}, []
    for k in range(COPIES):
        shift = np.array([k * DX, 0.0, 0.0])
        for c in base.components:
            comps.append(Component(f"{c.name}{k}", {p: v + shift for p, v in c.points.items()}, fixed=c.fixed))
            layers[f"{c.name}{k}"] = LAYERS[c.name]
        for c in base.connections:
            if isinstance(c, Pin):
                conns.append(Pin(PointRef(f"{c.a.component}{k}", c.a.point), PointRef(f"{c.b.component}{k}", c.b.point)))
        s = tr.states.copy()
        # a component's local frame is the world at its drawn pose: rotate about its own
        # origin, so re-express the copy's translation for the rotated frame
        ca, sa = np.cos(s[..., 5]), np.sin(s[..., 5])
        s[..., 0] = tr.states[..., 0] + k * DX - (ca * k * DX)
        s[..., 1] = tr.states[..., 1] - (sa * k * DX)
        states.append(s)
    asm = Assembly("five four-bars", comps, conns)
    names = [c.name for c in comps]
    return asm, layers, names, np.concatenate(states, axis=1), tr.phases


def trimesh_links(asm: Assembly, profile: PrintProfile):
    """Baseline: every link as trimesh primitives (cylinders, convex hull) and trimesh.boolean.difference."""
    import trimesh

    from mechhw.fab.solids import segments

    pins = {}
    for c in asm.connections:
        for ref in (c.a, c.b):
            pins.setdefault(ref.component, []).append(asm.component(ref.component).points[ref.point][:2])
    out = []
    R, r, t = profile.link_radius, profile.pin_hole_radius, profile.link_thickness
    for comp in asm.components:
        discs = [trimesh.creation.cylinder(R, t, sections=segments(R, profile),
                                           transform=trimesh.transformations.translation_matrix([*p[:2], t / 2]))
                 for p in comp.points.values()]
        hull = trimesh.util.concatenate(discs).convex_hull
        holes = [trimesh.creation.cylinder(r / np.cos(np.pi / segments(r, profile)), t + 2,
                                           sections=segments(r, profile),
                                           transform=trimesh.transformations.translation_matrix([*p, t / 2]))
                 for p in pins.get(comp.name, [])]
        out.append(trimesh.boolean.difference([hull, *holes], engine="manifold"))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args(argv)
    repeat = 2 if args.quick else 5
    profile = PrintProfile()
    asm, layers, names, states, phases = twenty_components()

    parts = build_parts(asm, layers, profile)
    n_parts = len(parts.parts)
    t_build = best_of(lambda: build_parts(asm, layers, profile), repeat)
    t_trimesh = best_of(lambda: trimesh_links(asm, profile), repeat)
    # compare like with like: manifold direct for the 20 links alone
    from mechhw.fab import solids

    def manifold_links():
        holes = {}
        for c in asm.connections:
            for ref in (c.a, c.b):
                holes.setdefault(ref.component, []).append(asm.component(ref.component).points[ref.point][:2])
        links = [solids.link(np.array([p[:2] for p in c.points.values()]), holes.get(c.name, []),
                             profile.link_thickness, profile) for c in asm.components]
        for link in links:  # a triangle mesh out, as the trimesh route gives
            solids.mesh_arrays(link)
        return [link.volume() for link in links]

    t_m3_links = best_of(manifold_links, repeat)
    vol_tm = sum(m.volume for m in trimesh_links(asm, profile))
    vol_m3 = sum(manifold_links())

    import tempfile

    out = Path(tempfile.mkdtemp())
    t_export = best_of(lambda: fabrication_files(parts, names, phases, states, out), repeat)
    files = fabrication_files(parts, names, phases, states, out)
    size = sum(len(b) for b in files.values())

    tracemalloc.start()
    parts2 = build_parts(asm, layers, profile)
    fabrication_files(parts2, names, phases, states, out)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux -> MiB

    text = f"""{HEADING}

{machine()}. `python benchmarks/bench_fab.py{' --quick' if args.quick else ''}`: five bundled four-bars
side by side, 20 components -> {n_parts} parts (20 links, 20 pins, 20 caps), arc tolerance
{profile.arc_tolerance} mm; best of {repeat}.

| step | time | baseline (same run) | ratio |
|---|---:|---:|---:|
| 20 links to triangle meshes, manifold3d direct (`fab.solids.link`) | {t_m3_links * 1e3:.1f} ms | trimesh primitives + `trimesh.boolean.difference`: {t_trimesh * 1e3:.1f} ms | {t_trimesh / t_m3_links:.1f}x faster |
| all {n_parts} parts (`build_parts`, layers, pins, caps, min-wall checks) | {t_build * 1e3:.1f} ms | | |
| every file: {len(files)} files, {size / 1e6:.2f} MB (STLs, 3MF, motion.csv at 72 phases, SVG, DXF) | {t_export * 1e3:.0f} ms | | |

Link volume, trimesh route vs manifold direct: {vol_tm:.1f} vs {vol_m3:.1f} mm^3 (same polygons).
Peak memory of one build + export: {peak / 2**20:.1f} MiB on the Python heap (tracemalloc; manifold's
C++ heap not included), process peak RSS {rss:.0f} MiB (includes the imports).
"""
    write_section(HEADING, text)
    print(text)


if __name__ == "__main__":
    main()
