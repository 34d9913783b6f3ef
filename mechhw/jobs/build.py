"""`mechhw build`: a character or design file in; printable parts, their motion and a report out.

Stages (paper Sec. 6.2-6.4): read (a character is designed first, ``design.drivetrain``) ->
pins to the ground become shafts -> simulate 360 phases -> find the gears and which pairs mesh
-> collision sets and the layer solve (meshing gears share a layer; parts on one shaft keep
every part the shaft passes through out of their span) -> the 3-D check -> supports (walls
below and above the stack) -> solids (``mechhw.fab``) -> the exact check: every pair of
parts placed by motion.csv, intersected with manifold3d at every checked phase -> files.

Every output is written together, or none is (``files.atomic.write_all``). Lengths mm.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import numpy as np

from mechhw.design.assembly import Assembly, Fixed, Phase, Pin, PointOnLine
from mechhw.design.printing import DEFAULT_PROFILE, PrintProfile
from mechhw.errors import FabricationError, InputError, require

__all__ = ["BuildResult", "build_file", "grounded_to_shafts", "find_gears", "intersections", "STEPS", "MOTION_STEPS"]

STEPS = 360  # simulated phases (the collision sets and the 3-D check)
MOTION_STEPS = 72  # phases of motion.csv and of the exact check
MODULES = (2.0, 1.5, 1.25, 1.0)  # gear modules tried, in order, when a design file gives none
PLA_DENSITY = 1.24  # g/cm^3, for the filament estimate


@dataclasses.dataclass
class Gear:
    """A spur gear found in an assembly: its pitch radius, module and teeth, mm."""

    name: str
    radius: float
    module: float
    teeth: int
    phase: float = 0.0  # rad, local angle of one tooth (set so meshing pairs engage at phase 0)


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


def find_gears(asm: Assembly, model, states0: np.ndarray, modules: dict | None = None,
               warnings: list | None = None) -> tuple[dict, list]:
    """The spur gears of ``asm`` and the pairs that mesh.

    A gear is a component on a shaft with points ``O`` (its axis) and ``pitch`` (on its pitch
    circle); two gears mesh when a constant-ratio ``phase`` connection with a negative ratio
    joins them and their axes are r1 + r2 apart at phase 0 (states0 (N, 6)). ``modules``
    {gear: mm} fixes a module (a character's design gives it); otherwise each meshing group
    takes the first of ``MODULES`` that gives every gear in it an integer tooth count >= 8.
    Tooth phases are set along the meshing graph so that each pair engages at phase 0.
    Returns ({name: Gear}, [(a, b)], {name: pitch radius} of every gear, toothed or not).
    """
    warnings = warnings if warnings is not None else []
    on_shaft = {c.component for c in asm.all_connections() if isinstance(c, Fixed) and c.free_phase}
    radius = {c.name: float(np.linalg.norm(c.points["pitch"][:2] - c.points["O"][:2]))
              for c in asm.components if c.name in on_shaft and "O" in c.points and "pitch" in c.points}
    radius = {k: v for k, v in radius.items() if v > 0}
    ci = {n: i for i, n in enumerate(model.comp_names)}

    def centre(n):
        return states0[ci[n], :2] + _rot(states0[ci[n], 5]) @ asm.component(n).points["O"][:2]

    mesh = []
    for c in asm.connections:
        if not isinstance(c, Phase) or c.a not in radius or c.b not in radius:
            continue
        if c.profile is not None:
            warnings.append(f"gears {c.a}, {c.b}: a non-circular pair is drawn as tip circles, without teeth")
            continue
        if c.ratio >= 0:
            continue  # 1: keyed on one shaft; other positive ratios are not external pairs
        d = float(np.linalg.norm(centre(c.a) - centre(c.b)))
        if abs(d - radius[c.a] - radius[c.b]) > 1e-3 or abs(abs(c.ratio) - radius[c.b] / radius[c.a]) > 1e-6:
            warnings.append(f"gears {c.a}, {c.b}: axes {d:.3f} mm apart, ratio {c.ratio:g}, do not fit pitch radii "
                            f"{radius[c.a]:.3f} and {radius[c.b]:.3f} mm: not meshed")
            continue
        mesh.append((c.a, c.b))
    groups = _groups(list(radius), mesh)
    gears: dict[str, Gear] = {}
    for g in groups:
        m = next((modules[n] for n in g if modules and n in modules), None)
        cands = [m] if m is not None else MODULES
        for mod in cands:
            z = {n: 2 * radius[n] / mod for n in g}
            if all(abs(v - round(v)) < 1e-6 and round(v) >= 8 for v in z.values()):
                break
        else:
            if len(g) == 1:  # meshes with no spur gear (a non-circular pair's member): a toothless disc
                warnings.append(f"gear {next(iter(g))}: no integer tooth count on modules {list(cands)} mm; "
                                "made as a disc of its pitch radius plus one module")
                continue
            raise FabricationError(f"gears {', '.join(sorted(g))}: pitch radii {[round(radius[n], 4) for n in sorted(g)]} "
                                   f"mm give no integer tooth count >= 8 on modules {list(cands)} mm")
        for n in g:
            gears[n] = Gear(n, radius[n], float(mod), int(round(z[n])))
    # tooth phases: breadth-first along the meshes, a tooth of the first gear on its first contact
    adj: dict[str, list[str]] = {}
    for a, b in mesh:
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, []).append(a)
    done = set()
    for start in gears:
        if start in done:
            continue
        done.add(start)
        queue = [start]
        while queue:
            a = queue.pop(0)
            for b in adj.get(a, []):
                if b in done:
                    continue
                ga, gb = gears[a], gears[b]
                u = centre(b) - centre(a)
                th = np.arctan2(u[1], u[0])
                wa = states0[ci[a], 5] + ga.phase  # world angle of one of a's teeth
                pa = 2 * np.pi / ga.teeth
                delta = (wa - th) % pa  # a's nearest tooth lies delta past the contact line
                wb = th + np.pi + np.pi / gb.teeth - delta * ga.teeth / gb.teeth
                gb.phase = float(wb - states0[ci[b], 5])
                done.add(b)
                queue.append(b)
    return gears, mesh, radius


def _rot(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def _groups(names: list[str], pairs: list) -> list[set]:
    """Connected groups of ``names`` under ``pairs`` (each name in exactly one group)."""
    parent = {n: n for n in names}

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in pairs:
        parent[find(a)] = find(b)
    out: dict[str, set] = {}
    for n in names:
        out.setdefault(find(n), set()).add(n)
    return list(out.values())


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
    (vectorized), then the candidates are intersected. ``skip_pairs`` names pairs meant to
    touch (a pin and the cap pressed on it)."""
    P = len(solids)
    skip = {frozenset(p) for p in skip_pairs}
    corners = np.array([[[x, y, z] for x in (b[0], b[3]) for y in (b[1], b[4]) for z in (b[2], b[5])]
                        for b in (np.asarray(s.bounding_box(), float) for s in solids)])  # (P, 8, 3)
    w = np.einsum("tpij,pkj->tpki", place[:, :, :3, :3], corners) + place[:, :, None, :3, 3]
    lo, hi = w.min(2), w.max(2)  # (T, P, 3)
    over = np.all((np.minimum(hi[:, :, None], hi[:, None]) - np.maximum(lo[:, :, None], lo[:, None])) > 0, -1)
    iu = np.triu(np.ones((P, P), bool), 1)
    found: dict[tuple[int, int], tuple[float, float]] = {}
    for t, i, j in zip(*np.nonzero(over & iu[None])):
        if (i, j) in found or frozenset((names[i], names[j])) in skip:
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
    first); ``walls`` overrides the automatic choice of support-wall slices; ``progress(msg)``
    gets one line per stage. Raises ``InputError`` (bad file), ``FabricationError`` or
    ``LayeringInfeasible`` (exit 3, nothing written)."""
    from mechhw.design import layering, outlines, solver
    from mechhw.fab.export import fabrication_files
    from mechhw.fab.motion import placements
    from mechhw.fab.parts import WallSpec, build_parts, layer_stack
    from mechhw.fab.gears import spur_outline
    from mechhw.fab.parts import GearShape, OutlineShape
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
    gears, meshing, pitch = find_gears(asm, model, tr.states[0], modules, warnings)
    gshapes = {n: GearShape(spur_outline(g.module, g.teeth, prof, phase=g.phase), "O") for n, g in gears.items()}
    gshapes.update({n: OutlineShape(v) for n, v in polys.items() if n not in gshapes})  # character parts
    mod = {n: gears[n].module if n in gears else (modules or {}).get(n, MODULES[-1]) for n in pitch}
    tip = {n: (asm.component(n).points["O"][:2], r + mod[n]) for n, r in pitch.items()}
    for n in pitch:
        if n not in gears:
            gshapes[n] = GearShape(outlines.circle((0.0, 0.0), tip[n][1], 4 * outlines.SEGMENTS), "O")
    links = {c.name: outlines.link_outline(np.array([v[:2] for v in c.points.values()]), 2 * prof.link_radius)
             for c in asm.components if c.points and c.name not in tip and c.name not in polys}
    outl = outlines.component_outlines(model, width=2 * prof.link_radius, gears=tip, polygons={**links, **polys})
    sec["simulate"] = clock() - t
    log(f"simulated {len(model.comp_names)} components over {STEPS} phases; {len(gears)} gears, "
        f"{len(meshing)} meshing pair(s)")

    t = clock()
    clearance = max(0.5, 2 * prof.pin_clearance)  # mm between parts sharing a layer
    # a slider's pin (point_on_line) crosses the layers between its carrier and its guide like a pin does
    pins = [tuple(model.point_names[model.pin_a[k]].split(".", 1)) + tuple(model.point_names[model.pin_b[k]].split(".", 1))
            for k in range(len(model.pin_a))]
    pins += [(c.a.component, c.a.point, c.b.component, c.b.point) for c in asm.connections if isinstance(c, PointOnLine)]
    col = layering.collision_sets(tr, outl, clearance=clearance, pin_radius=prof.head_radius, meshing=meshing,
                                  pins=pins)
    swept = _swept(col, tr, outl, every=3)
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
    shaft_r = prof.bearing_radius + 0.5 * clearance
    grid, plan = _supports(col, swept, zc, th, shaft_r, walls)
    top = float(bottom[-1] + lt[-1])
    specs = []
    for k, wz in zip(plan.walls, plan.wall_z):
        names = [s for s, on in plan.supported.items() if k in on]
        xy = np.array([_shaft_xy(col, s) for s in names]).reshape(-1, 2)
        if not len(xy):
            continue
        below = wz < top / 2
        z = -prof.layer_gap - prof.link_thickness if below else top + prof.layer_gap
        disc = outlines.circle((0, 0), prof.bearing_radius + prof.link_margin, 64)
        hull = outlines.convex_hull((xy[:, None] + disc[None]).reshape(-1, 2))
        specs.append(WallSpec("bottom" if below else "top", hull, z, prof.link_thickness, xy))
    specs += _body_plates(src, polys_fixed, thick_in, specs, top, prof)
    for s in plan.unsupported:
        warnings.append(f"support shaft '{s}' is unsupported: a moving part sweeps across it between its parts and every wall")
    sec["supports"] = clock() - t
    log(f"supports: {len(specs)} wall(s), {len(plan.supported)} shaft(s) held, {len(plan.unsupported)} unsupported")

    t = clock()
    fixed = tuple(n for n in model.comp_names if n not in layers)
    parts = build_parts(asm, layers, prof, shapes=gshapes, thickness=thick, walls=specs, trajectory=tr, skip=fixed)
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


def _swept(col, tr, outl, every: int = 3):
    """Swept areas of the layered parts from every ``every``-th sample, each grown by half the
    farthest any vertex moves in ``every`` samples (at most ``every`` times the one-step pad)."""
    from mechhw.design import support

    sub = dataclasses.replace(tr, states=tr.states[::every], phases=tr.phases[::every])
    return support.swept_areas(dataclasses.replace(col, pad=col.pad * every), sub, outl)


def _supports(col, swept, z: np.ndarray, thickness: np.ndarray, shaft_radius: float, walls=None):
    """Voxel grid (1 mm) and support plan: shafts are ``col.shafts`` grouped by axis; walls are
    the free slices below and above the stack that hold some shaft (or exactly ``walls``)."""
    from mechhw.design import support

    by_xy: dict = {}
    for name, k, xy in col.shafts:
        key = tuple(np.round(np.asarray(xy, float) * 1e6).astype(np.int64))
        e = by_xy.setdefault(key, ([], [], np.asarray(xy, float)))
        e[0].append(name)
        e[1].append(k)
    shafts = [support.Shaft(" + ".join(n), xy, sorted(set(ks)), shaft_radius) for n, ks, xy in by_xy.values()]
    zlo, zhi = z - thickness / 2, z + thickness / 2
    grid = support.voxelize(swept, zlo, zhi, 1.0, extra_xy=np.array([s.xy for s in shafts]).reshape(-1, 2))
    if walls is None:
        nz = grid.shape[2]
        reach = [support.reachable(grid, s) for s in shafts]
        walls = [k for k in (0, nz - 1) if any(k in r for r in reach)]
    return grid, support.plan(grid, shafts, walls)


def _fixed_names(asm: Assembly) -> list[str]:
    """Components held fixed (not on a shaft): the ground, a character's body."""
    return [c.component for c in asm.all_connections() if isinstance(c, Fixed) and not c.free_phase]


def _body_plates(src: Assembly, polys: dict, thick: dict, walls: list, top: float, prof) -> list:
    """A fixed character part (the body) as a plate above the stack and its top wall, with a
    bearing for every shaft that the top wall holds and that lies inside its outline."""
    from mechhw.fab.motion import pose_matrices
    from mechhw.fab.parts import WallSpec

    shapely = require("shapely", "sat")
    out = []
    up = [w for w in walls if w.name == "top"]
    z = (up[0].z + up[0].thickness if up else top) + prof.layer_gap
    for n, v in polys.items():
        c = src.component(n)
        P = pose_matrices(np.concatenate([c.position, c.euler]))
        world = v @ P[:2, :2].T + P[:2, 3]
        ring = shapely.Polygon(world)
        held = [xy for w in up for xy in np.asarray(w.bearings, float)
                if ring.buffer(-(prof.bearing_radius + prof.min_wall)).contains(shapely.Point(xy))]
        t = float(thick.get(n, prof.link_thickness))
        out.append(WallSpec(n, world, z, t, np.array(held).reshape(-1, 2)))
        z += t + prof.layer_gap
    return out


def _shift(old, new) -> np.ndarray:
    """(2,) mm: how far ``grounded_to_shafts`` moved a component's local origin (old minus new points)."""
    k = next(iter(old.points), None)
    return (old.points[k] - new.points[k])[:2] if k is not None else np.zeros(2)


def _shaft_xy(col, name: str) -> np.ndarray:
    """World xy (2,) of the support shaft ``name`` ("a + b" names of ``col.shafts`` joined)."""
    first = name.split(" + ")[0]
    for n, _, xy in col.shafts:
        if n == first:
            return np.asarray(xy, float)
    raise KeyError(name)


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
