"""`mechhw build`: a character or design file in; printable parts, their motion and a report out.

Stages (paper Sec. 6.2-6.4): read (a character is designed first, ``design.drivetrain``) ->
pins to the ground become shafts -> simulate 360 phases -> find the gears and which pairs mesh
-> collision sets and the layer solve (meshing gears share a layer; parts on one shaft keep
every part the shaft passes through out of their span) -> the 3-D check -> supports (walls
below, above and between the layers: ``jobs.build_supports``) -> solids (``mechhw.fab``) ->
the exact check: every pair of parts placed by motion.csv, intersected with manifold3d at
every checked phase -> files.

Every output is written together, or none is (``files.atomic.write_all``). Lengths mm.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import numpy as np

from mechhw.design.assembly import Assembly, Fixed, Pin, PointOnLine
from mechhw.design.printing import DEFAULT_PROFILE, PrintProfile
from mechhw.errors import FabricationError, InputError, require
from mechhw.fab.gear_plan import groups as _groups

__all__ = ["BuildResult", "build_file", "grounded_to_shafts", "intersections", "STEPS", "MOTION_STEPS"]

STEPS = 360  # simulated phases (the collision sets and the 3-D check)
MOTION_STEPS = 72  # phases of motion.csv and of the exact check
MODULES = (2.0, 1.5, 1.25, 1.0)  # gear modules tried, in order, when a design file gives none
PLA_DENSITY = 1.24  # g/cm^3, for the filament estimate


@dataclasses.dataclass
class BuildResult:
    """What a build made: the parts, layering, supports, checks and the written files."""

    name: str
    assembly: Assembly
    parts: object  # fab.parts.PartSet
    layering: object  # design.layering.Result
    stats: dict
    pins: list  # (part name, length mm, layers spanned)
    supports: object  # design.support.SupportPlan
    gears: dict
    meshing: list
    warnings: list[str]
    volumes: dict  # part name -> mm^3
    checked_phases: int
    seconds: dict
    files: list[Path]

    def summary(self) -> str:
        r = self.layering
        vol = sum(self.volumes.values())
        s = (f"{self.name}: {len(self.parts.parts)} parts on {r.count} layers "
             f"({'proven optimal' if r.optimal else 'not proven'}, pin length {r.pin_length}), "
             f"{vol / 1000:.1f} cm^3, {vol / 1000 * PLA_DENSITY:.1f} g of filament; "
             f"no two parts meet at {self.checked_phases} phases")
        if self.supports.unsupported:
            s += f"; unsupported shafts: {', '.join(self.supports.unsupported)}"
        if self.warnings:
            s += f"; {len(self.warnings)} warning(s) in report.md"
        return s


# ----- preparing the assembly ---------------------------------------------------------------------
def grounded_to_shafts(asm: Assembly) -> Assembly:
    """A flat copy (every z set to 0: the layers decide the heights) in which every moving
    component pinned to a fixed one at a single point turns on a
    shaft there instead: its origin moved to the pin (points shifted, so nothing moves in the
    world) and the pin replaced by ``Fixed(free_phase=True)``, the form ``mechhw.fab`` makes
    shafts and support bearings from. Components already on a shaft through that point just
    lose the pin."""
    asm = copy.deepcopy(asm)
    for c in asm.components:  # the layers decide every height: drop the drawn z (gear planes of a design)
        c.position = c.position * np.array([1.0, 1.0, 0.0])
        c.points = {k: v * np.array([1.0, 1.0, 0.0]) for k, v in c.points.items()}
        if c.com is not None:
            c.com = c.com * np.array([1.0, 1.0, 0.0])
    fixed = {c.component for c in asm.all_connections() if isinstance(c, Fixed) and not c.free_phase}
    shafted = {c.component for c in asm.all_connections() if isinstance(c, Fixed) and c.free_phase}
    ground_pins: dict[str, list[int]] = {}
    for k, c in enumerate(asm.connections):
        if isinstance(c, Pin) and (c.a.component in fixed) != (c.b.component in fixed):
            ground_pins.setdefault(c.b.component if c.a.component in fixed else c.a.component, []).append(k)
    drop = set()
    for name, ks in ground_pins.items():
        if len(ks) != 1:
            continue  # welded to the ground at two points: left as pins
        conn = asm.connections[ks[0]]
        if np.linalg.norm(np.asarray(conn.axis, float)[:2]) > 1e-9:
            continue
        ref = conn.b if conn.a.component in fixed else conn.a
        comp = asm.component(name)
        q = comp.points[ref.point].copy()
        if name in shafted:
            if np.linalg.norm(q[:2]) <= 1e-6:
                drop.add(ks[0])
            continue
        from mechhw.fab.motion import pose_matrices

        R = pose_matrices(np.concatenate([comp.position, comp.euler]))[:3, :3]
        comp.position = comp.position + R @ q
        comp.points = {k: v - q for k, v in comp.points.items()}
        if comp.com is not None:
            comp.com = comp.com - q
        asm.connections[ks[0]] = Fixed(name, free_phase=True)
    asm.connections = [c for k, c in enumerate(asm.connections) if k not in drop]
    return asm


# ----- layering ----------------------------------------------------------------------------------
def layer_instance(col, swept, meshing: list, shaft_radius: float):
    """The layering instance of collision sets ``col`` with every meshing group merged into one
    node (its members share a layer) and a "not between" chain along every shaft that carries
    two or more parts (``swept`` areas hit by the shaft's disc of ``shaft_radius`` mm are kept
    out of the span). Returns (Instance over the nodes, node of each ``col`` component (n,))."""
    shapely = require("shapely", "sat")
    from mechhw.design.layering import Instance

    names = list(col.names)
    groups = _groups(names, [(a, b) for a, b in meshing if a in names and b in names])
    node_of = np.zeros(len(names), int)
    node_names = []
    for k, g in enumerate(sorted(groups, key=lambda g: min(names.index(n) for n in g))):
        for n in g:
            node_of[names.index(n)] = k
        node_names.append("+".join(sorted(g, key=names.index)))
    e = node_of[col.pairs()] if len(col.pairs()) else np.zeros((0, 2), int)
    same = e[:, 0] == e[:, 1]
    if same.any():
        i, j = col.pairs()[np.flatnonzero(same)[0]]
        raise FabricationError(f"{names[i]} and {names[j]} collide but must share a layer (they mesh with "
                               f"the same gear train {node_names[e[same][0, 0]]})")
    pa, pb, cr = [], [], []
    for a, b, crosses in col.pins:
        pa.append(node_of[a])
        pb.append(node_of[b])
        cr.append(np.unique(node_of[np.asarray(crosses, int)]))
    by_xy: dict = {}
    for _, k, xy in col.shafts:
        key = tuple(np.round(np.asarray(xy, float) * 1e6).astype(np.int64))
        by_xy.setdefault(key, (np.asarray(xy, float), []))[1].append(k)
    for xy, ks in by_xy.values():
        ks = sorted(set(ks))
        if len(ks) < 2:
            continue
        disc = shapely.buffer(shapely.points(xy), shaft_radius, quad_segs=8)
        hit = np.flatnonzero(shapely.intersects(np.asarray(swept, dtype=object), disc))
        hit = np.setdiff1d(np.unique(node_of[hit]), node_of[ks])
        for a, b in zip(ks[:-1], ks[1:]):
            if node_of[a] != node_of[b]:
                pa.append(node_of[a])
                pb.append(node_of[b])
                cr.append(hit)
    pa, pb = np.array(pa, int), np.array(pb, int)
    cr = [np.setdiff1d(c, [a, b]) for a, b, c in zip(pa, pb, cr)]
    return Instance(node_names, np.unique(np.sort(e, 1), axis=0).reshape(-1, 2), pa, pb, cr), node_of


# ----- the exact check -----------------------------------------------------------------------------
def intersections(solids: list, names: list[str], place: np.ndarray, phases: np.ndarray,
                  skip_pairs=(), tol: float = 1e-3) -> list[tuple[str, str, float, float]]:
    """Pairs of parts whose solids, placed by ``place`` (T, P, 4, 4) mm, overlap by more than
    ``tol`` mm^3 at some phase (T,) rev: [(a, b, phase, volume)], the first phase of each pair.

    ``solids`` manifold3d Manifolds in their print frames; bounding boxes are compared first
    (vectorized), then the z slabs and 2-D shadows of ``fab.overlap`` (which never drop a pair
    that shares volume), and only the pairs left are intersected. ``skip_pairs`` names pairs
    meant to touch (a pin and the cap pressed on it)."""
    from mechhw.fab.overlap import candidates, slabs

    P = len(solids)
    skip = {frozenset(p) for p in skip_pairs}
    corners = np.array([[[x, y, z] for x in (b[0], b[3]) for y in (b[1], b[4]) for z in (b[2], b[5])]
                        for b in (np.asarray(s.bounding_box(), float) for s in solids)])  # (P, 8, 3)
    w = np.einsum("tpij,pkj->tpki", place[:, :, :3, :3], corners) + place[:, :, None, :3, 3]
    lo, hi = w.min(2), w.max(2)  # (T, P, 3)
    over = np.all((np.minimum(hi[:, :, None], hi[:, None]) - np.maximum(lo[:, :, None], lo[:, None])) > 0, -1)
    iu = np.triu(np.ones((P, P), bool), 1)
    index = {n: k for k, n in enumerate(names)}
    for a, b in (tuple(p) for p in skip if len(p) == 2 and p <= index.keys()):
        iu[index[a], index[b]] = iu[index[b], index[a]] = False
    triples = np.argwhere(over & iu[None])  # (n, 3) t, i, j in phase order
    triples = candidates([slabs(s) for s in solids], place, triples)
    found: dict[tuple[int, int], tuple[float, float]] = {}
    for t, i, j in triples:
        if (i, j) in found:
            continue
        a = solids[i].transform(place[t, i, :3, :])
        b = solids[j].transform(place[t, j, :3, :])
        v = (a ^ b).volume()
        if v > tol:
            found[(int(i), int(j))] = (float(phases[t]), float(v))
    return [(names[i], names[j], ph, v) for (i, j), (ph, v) in sorted(found.items(), key=lambda kv: kv[1][0])]


# ----- the job -------------------------------------------------------------------------------------
def _is_character(path) -> bool:
    from mechhw.files.toml import read_toml

    data = read_toml(path)
    return "actuations" in data or "body" in data


def _load(path, log, designed=None):
    """(assembly, polygons {part: (k, 2)}, thickness {part: mm}, modules {gear: mm}, profile, stats, character);
    ``designed``: the character's ``drivetrain.Design`` when it was designed already."""
    path = Path(path)
    if designed is not None:
        ch, des = designed.character, designed
    elif _is_character(path):
        from mechhw.design.drivetrain import design
        from mechhw.files import database as dbfile
        from mechhw.files.character import load_character

        ch = load_character(path)
        log(f"design {ch.name}: {len(ch.actuations)} curve(s)")
        des = design(ch, dbfile.default_database())
    if designed is not None or _is_character(path):
        polys = {p.name: np.asarray(p.outline, float)[:, :2] for p in ch.parts if getattr(p, "outline", None) is not None}
        thick = {p.name: float(p.thickness) for p in ch.parts if getattr(p, "thickness", None)}
        modules = {g["name"]: float(g["module"]) for g in des.gears if "module" in g}
        prof = getattr(ch, "print_profile", None) or DEFAULT_PROFILE
        return des.assembly, polys, thick, modules, prof, len(des.curves)
    from mechhw.files.assembly import load_assembly

    asm = load_assembly(path)
    return asm, {}, {}, {}, DEFAULT_PROFILE, None


def build_file(path, out, profile: PrintProfile | None = None, check_steps: int = MOTION_STEPS,
               walls: list[int] | None = None, progress=print, clock=time.perf_counter, design=None) -> BuildResult:
    """Build the character or design file ``path`` into ``out`` (see the module doc).

    ``design``: the ``drivetrain.Design`` of the character ``path`` when it is designed already
    (it is then not designed again).

    ``check_steps`` of the 72 motion phases are intersected exactly (evenly spaced, phase 0
    first); ``walls`` (slots: 0 below the layer stack, k between layers k-1 and k, m above it)
    overrides the automatic choice of support walls and a character's ``[supports]``; ``progress(msg)``
    gets one line per stage. Raises ``InputError`` (bad file), ``FabricationError`` or
    ``LayeringInfeasible`` (exit 3, nothing written)."""
    from mechhw.design import layering, outlines, solver
    from mechhw.fab.export import fabrication_files
    from mechhw.fab.motion import placements
    from mechhw.fab.parts import build_parts, layer_stack
    from mechhw.jobs.build_supports import body_plates, design_walls, layer_pins, swept_parts
    from mechhw.fab.gear_plan import plan_gears
    from mechhw.fab.parts import OutlineShape
    from mechhw.files.assembly import dump_assembly
    from mechhw.files.atomic import write_all
    from mechhw.render.build import layers_png, parts_gif
    from mechhw.files.report import report_md

    if not 1 <= check_steps <= MOTION_STEPS or MOTION_STEPS % check_steps:
        raise InputError("<command line>", "check_steps", f"must divide {MOTION_STEPS}, got {check_steps}")
    log = progress or (lambda msg: None)
    sec: dict[str, float] = {}
    t0 = clock()
    src, polys, thick_in, modules, prof, n_mech = _load(path, log, design)
    wall_source = ("<build_file>", "walls")
    if walls is None and _is_character(path):
        from mechhw.files.character import load_supports

        walls, wall_source = load_supports(path), (str(path), "supports.walls")
    prof = profile or prof
    # a gap holds a pin's head under one layer and another pin's cap over the layer below, side by side in z
    gap = prof.head_height * 2 + prof.axial_clearance * 3
    if prof.layer_gap < gap:
        prof = dataclasses.replace(prof, layer_gap=gap)
    warnings: list[str] = []
    sec["design"] = clock() - t0

    t = clock()
    asm = grounded_to_shafts(src)
    polys = {n: v - _shift(src.component(n), asm.component(n)) for n, v in polys.items()}  # into the new frames
    held = set(_fixed_names(asm))
    for c in asm.connections:  # what the fixed parts would hold is not printed (they are not)
        if isinstance(c, (Pin, PointOnLine)) and {c.a.component, c.b.component} & held:
            warnings.append(f"{type(c).__name__} {c.a}-{c.b} to the fixed part is not printed: "
                            "add its guide or bearing to the support walls yourself")
    polys_fixed = {n: polys.pop(n) for n in list(polys) if n in held}  # printed as plates above the stack
    tr = solver.simulate(asm, steps=STEPS)
    model = tr.model
    gp = plan_gears(asm, tr, prof, modules, warnings)  # spur and non-circular teeth, or discs
    gears, meshing, pitch, tip = gp.gears, gp.meshing, gp.pitch, gp.tips
    gshapes = dict(gp.shapes)
    gshapes.update({n: OutlineShape(v) for n, v in polys.items() if n not in gshapes})  # character parts
    links = {c.name: outlines.link_outline(np.array([v[:2] for v in c.points.values()]), 2 * prof.link_radius)
             for c in asm.components if c.points and c.name not in tip and c.name not in polys}
    outl = outlines.component_outlines(model, width=2 * prof.link_radius, gears=tip, polygons={**links, **polys})
    sec["simulate"] = clock() - t
    log(f"simulated {len(model.comp_names)} components over {STEPS} phases; {len(gears)} gears, "
        f"{len(meshing)} meshing pair(s)")

    t = clock()
    clearance = max(0.5, 2 * prof.pin_clearance)  # mm between parts sharing a layer
    pins = layer_pins(model, asm)  # the model's pins and the sliders' (point_on_line) pins
    col = layering.collision_sets(tr, outl, clearance=clearance, pin_radius=prof.head_radius, meshing=meshing,
                                  pins=pins)
    swept = swept_parts(col, tr, outl, every=3)
    inst, node_of = layer_instance(col, swept, meshing, prof.bearing_radius + prof.head_margin)
    res_nodes = layering.solve(inst)
    L = res_nodes.layers[node_of]
    layers = {n: int(L[k]) for k, n in enumerate(col.names)}
    thick = {n: float(thick_in.get(n, prof.link_thickness)) for n in col.names}
    bottom, lt = layer_stack(layers, thick, prof.layer_gap)
    zc = np.array([bottom[layers[n]] + lt[layers[n]] / 2 for n in col.names])
    th = np.array([thick[n] for n in col.names])
    clashes = layering.planar_collisions(col, tr, outl, zc, th)
    if clashes:
        raise FabricationError(f"the layered design still collides: {clashes[0]}")
    sec["layering"] = clock() - t
    log(f"{res_nodes.count} layers (lower bound {res_nodes.lower_bound}), pin length {res_nodes.pin_length}, "
        f"{'proven optimal' if res_nodes.optimal else 'not proven'} in {res_nodes.seconds:.2f} s")

    t = clock()
    wp = design_walls(col, swept, asm, tr, pins, layers, thick, prof, clearance, walls, wall_source)
    plan, specs = wp.plan, list(wp.specs)
    bottom, lt = layer_stack(layers, thick, prof.layer_gap, wp.insert)
    specs += body_plates(src, polys_fixed, thick_in, specs, float(bottom[-1] + lt[-1]), prof)
    for s in plan.unsupported:
        warnings.append(f"support shaft '{s}' is unsupported: {plan.why.get(s, 'no wall reaches it')}")
    sec["supports"] = clock() - t
    log(f"supports: {len(plan.walls)} wall slot(s) {plan.walls} ({sum(0 < k < res_nodes.count for k in plan.walls)} "
        f"between layers), {len(plan.supported)} shaft(s) held, {len(plan.unsupported)} unsupported")

    t = clock()
    fixed = tuple(n for n in model.comp_names if n not in layers)
    parts = build_parts(asm, layers, prof, shapes=gshapes, thickness=thick, walls=specs, trajectory=tr, skip=fixed,
                        insert=wp.insert)
    warnings += parts.warnings
    ks = np.arange(0, STEPS, STEPS // MOTION_STEPS)
    place = placements(parts, list(model.comp_names), tr.states[ks])
    files = fabrication_files(parts, list(model.comp_names), tr.phases[ks], tr.states[ks], Path(out))
    sec["solids"] = clock() - t

    t = clock()
    names = parts.names()
    every = MOTION_STEPS // check_steps
    pairs = [(p.name, "cap:" + p.name.split(":", 1)[1]) for p in parts.parts if p.kind == "pin"]
    hits = intersections([p.solid for p in parts.parts], names, place[::every], tr.phases[ks][::every], pairs)
    if hits:
        a, b, ph, v = hits[0]
        raise FabricationError(f"parts {a} and {b} intersect ({v:.3g} mm^3) at phase {ph:.4f}"
                               + (f" (and {len(hits) - 1} more pair(s))" if len(hits) > 1 else ""))
    sec["check"] = clock() - t
    log(f"checked {len(names)} parts pairwise at {check_steps} phases: no intersection")

    t = clock()
    volumes = {p.name: float(p.solid.volume()) for p in parts.parts}
    out = Path(out)
    placed = _with_layer_z(asm, layers, bottom, lt, thick)
    pins = [(p.name, float(p.thickness - prof.head_height), _span(p.name, layers)) for p in parts.parts
            if p.kind == "pin"]
    stats = {"driving_mechanisms": n_mech, "components": len(src.components),
             "connections": len(src.all_connections()), "gears": len(pitch), "parts": len(parts.parts)}
    res = BuildResult(src.name, placed, parts, res_nodes, stats, pins, plan, gears, meshing, warnings, volumes,
                      check_steps, sec, [])
    files[out / "design.toml"] = dump_assembly(placed).encode()
    files[out / "animation.gif"] = parts_gif(parts, tr.phases[ks], place, src.name)
    files[out / "layers.png"] = layers_png(parts, place[0], src.name)
    files[out / "report.md"] = report_md(res, inst, PLA_DENSITY).encode()
    write_all(files)
    sec["files"] = clock() - t
    sec["total"] = clock() - t0
    res.files = sorted(files)
    return res


def _fixed_names(asm: Assembly) -> list[str]:
    """Components held fixed (not on a shaft): the ground, a character's body."""
    return [c.component for c in asm.all_connections() if isinstance(c, Fixed) and not c.free_phase]


def _shift(old, new) -> np.ndarray:
    """(2,) mm: how far ``grounded_to_shafts`` moved a component's local origin (old minus new points)."""
    k = next(iter(old.points), None)
    return (old.points[k] - new.points[k])[:2] if k is not None else np.zeros(2)


def _span(label: str, layers: dict) -> list[int]:
    """Layers (sorted) of the components a pin part ``pin:a.P-b.Q[+...]`` joins."""
    comps = {ref.split(".")[0] for conn in label.split(":", 1)[1].split("+") for ref in conn.split("-")}
    return sorted({layers[c] for c in comps if c in layers})


def _with_layer_z(asm: Assembly, layers: dict, bottom, lt, thick: dict) -> Assembly:
    """A copy with every layered component lifted to its layer centre (position z) and every pin's
    and slider's points at one common height, so the file still simulates."""
    out = copy.deepcopy(asm)
    z = {n: float(bottom[k] + lt[k] / 2) for n, k in layers.items()}
    for c in out.components:
        if c.name in z:
            c.position = c.position + np.array([0.0, 0.0, z[c.name] - c.position[2]])
            c.points = {k: np.array([v[0], v[1], 0.0]) for k, v in c.points.items()}
            if c.com is not None:
                c.com = np.array([c.com[0], c.com[1], 0.0])
    refs = []
    for conn in out.connections:
        if isinstance(conn, (Pin, PointOnLine)):
            refs.append((str(conn.a), str(conn.b)))
    groups = _groups(sorted({r for p in refs for r in p}), refs)
    for g in groups:
        comps = [r.split(".", 1) for r in g]
        zs = [z.get(c, out.component(c).position[2]) for c, _ in comps]
        zm = float(np.mean(zs))
        for (c, p), zc in zip(comps, zs):
            comp = out.component(c)
            if c in z:
                comp.points[p] = np.array([comp.points[p][0], comp.points[p][1], zm - zc])
    return out
