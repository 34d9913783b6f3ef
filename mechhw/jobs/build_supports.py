"""The supports stage of `mechhw build` (paper Sec. 6.3): which wall slots of the layer stack hold
which shafts, and the walls as parts.

The layered parts and the moving pins are voxelized by zone of the stack
(``design.support.stack_grid``): a wall can go below the stack, above it, or between two layers.
A slot holds a shaft when the shaft reaches it through free voxels and the free region around
the shaft in that slot reaches the rim of the mechanism (no pin's path encloses it). The slots
are the smallest cover of the shafts (exact; ties: fewest walls between layers, then fewest pins
crossing them), or the ones the caller gives. A wall between layers k-1 and k takes a wall
thickness plus a gap in the stack: every layer from k up moves up, and the pins across it get
longer. The designer's Layers panel (``jobs.gui.layer_scene``) plans its walls here too.
Lengths mm.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.errors import InputError, require

__all__ = ["layer_pins", "swept_parts", "design_walls", "body_plates", "WallPlan"]

INNER_COST = 1000.0  # a wall between layers costs more than any number of pins it lengthens


@dataclasses.dataclass
class WallPlan:
    """The support plan (``design.support.SupportPlan``, ``wall_z`` filled: bottom z of each
    wall), the walls as ``fab.parts.WallSpec`` pieces, the room ``insert`` (m,) mm the walls
    between layers take under each layer, and the shafts' world xy by name."""

    plan: object
    specs: list
    insert: np.ndarray
    shaft_xy: dict


def layer_pins(model, asm) -> list[tuple[str, str, str, str]]:
    """The pins the layering and the walls see: [(carrier, point, other, point)] names, every
    ``Pin`` of the ``model`` and every ``PointOnLine`` of ``asm`` (a slider's pin crosses the
    layers between its carrier and its guide as a pin does)."""
    from mechhw.design.assembly import PointOnLine

    name = model.point_names
    pins = [tuple(name[a].split(".", 1)) + tuple(name[b].split(".", 1)) for a, b in zip(model.pin_a, model.pin_b)]
    return pins + [(c.a.component, c.a.point, c.b.component, c.b.point) for c in asm.connections
                   if isinstance(c, PointOnLine)]


def swept_parts(col, tr, outl, every: int = 3):
    """Swept areas of the layered parts from every ``every``-th sample, each grown by half the
    farthest any vertex moves in ``every`` samples (at most ``every`` times the one-step pad)."""
    from mechhw.design import support

    sub = dataclasses.replace(tr, states=tr.states[::every], phases=tr.phases[::every])
    return support.swept_areas(dataclasses.replace(col, pad=col.pad * every), sub, outl)


def pin_paths(asm, tr, pins, names) -> tuple[list, np.ndarray, np.ndarray]:
    """World paths of the pins between two layered parts: (labels, paths (p, T, 2) mm of the
    pin's point on its carrier at every phase of ``tr``, (p, 2) indices in ``names`` of the
    two parts). ``pins`` [(a, point, b, point)], the carrier first."""
    from mechhw.design.sweep import world_points

    ix = {n: k for k, n in enumerate(names)}
    ci = {n: k for k, n in enumerate(tr.model.comp_names)}
    keep = [p for p in pins if p[0] in ix and p[2] in ix]
    if not keep:
        return [], np.zeros((0, len(tr.phases), 2)), np.zeros((0, 2), int)
    local = np.array([np.append(asm.component(a).points[pa][:2], 0.0) for a, pa, _, _ in keep])
    w = world_points(tr.states[None], np.array([ci[a] for a, *_ in keep]), local[None],
                     planar=tr.model.planar)[0, :, :, :2]  # (T, p, 2)
    labels = [f"pin {a}.{pa}-{b}.{pb}" for a, pa, b, pb in keep]
    return labels, np.transpose(w, (1, 0, 2)), np.array([[ix[a], ix[b]] for a, _, b, _ in keep], int)


def _sweeps(paths: np.ndarray, radius: float) -> list:
    """Areas (shapely) the discs of ``radius`` mm sweep along the closed paths (p, T, 2), grown by
    half the longest step between samples (the path between samples is inside that)."""
    shapely = require("shapely", "sat")
    out = []
    for w in paths:
        step = float(np.max(np.linalg.norm(np.diff(w, axis=0, append=w[:1]), axis=1), initial=0.0))
        line = shapely.LineString(np.concatenate([w, w[:1]])) if step > 1e-9 else shapely.Point(w[0])
        out.append(shapely.buffer(line, radius + 0.5 * step, quad_segs=8))
    return out


def design_walls(col, swept, asm, tr, pins, layers: dict, thick: dict, prof, clearance: float,
                 walls=None, source: tuple = ("<build_file>", "walls")) -> WallPlan:
    """Wall slots, the shafts each holds and the wall pieces, for the layered parts ``col``
    (``swept`` areas, layer per name ``layers``, thickness per name ``thick`` mm) and the
    ``pins`` [(carrier, point, other, point)] of ``asm`` over the trajectory ``tr``.
    ``walls``: the slots to use (0: below the stack, k: between layers k-1 and k, m: above),
    None for the smallest cover; a slot outside 0..m is an ``InputError`` naming ``source``
    (file, field)."""
    from mechhw.design import support
    from mechhw.fab.parts import layer_stack

    shapely = require("shapely", "sat")
    names = list(col.names)
    m = max(layers.values()) + 1
    by_xy: dict = {}
    for name, k, xy in col.shafts:
        key = tuple(np.round(np.asarray(xy, float) * 1e6).astype(np.int64))
        e = by_xy.setdefault(key, ([], [], np.asarray(xy, float)))
        e[0].append(name)
        e[1].append(k)
    shaft_r = prof.bearing_radius + 0.5 * clearance
    head_r = prof.head_radius + 0.5 * clearance  # a pin occupies the disc of its heads
    # in a slot, a crossing pin keeps the shaft's head (or cap) and the wall's bearing clear
    col_r = max(shaft_r, prof.bearing_radius + prof.head_margin + prof.pin_diameter / 2 + clearance - head_r)
    shafts = [support.Shaft(" + ".join(n), xy, sorted(set(ks)), col_r) for n, ks, xy in by_xy.values()]
    labels, paths, ends = pin_paths(asm, tr, pins, names)
    L = np.array([layers[n] for n in names], int)
    span = np.sort(L[ends], 1) if len(ends) else np.zeros((0, 2), int)
    grid = support.stack_grid(swept, L, _sweeps(paths, head_r), span, m, 1.0,
                              extra_xy=np.array([s.xy for s in shafts]).reshape(-1, 2))
    crossing = [np.flatnonzero((span[:, 0] < s) & (span[:, 1] >= s)) for s in range(m + 1)]
    cost = np.array([0.0 if s in (0, m) else INNER_COST + len(crossing[s]) for s in range(m + 1)])
    if walls is not None:
        bad = [k for k in walls if not (isinstance(k, (int, np.integer)) and 0 <= k <= m)]
        if bad:
            raise InputError(source[0], source[1], f"slot {bad[0]!r} is not in 0..{m} (0: below the stack, "
                                                   f"k: between layers k-1 and k, {m}: above; the layering has {m} "
                                                   "layers)")
    plan = support.plan_slots(grid, shafts, walls, cost, names + labels)
    ins = np.zeros(m)
    for s in plan.walls:
        if 0 < s < m and any(s in on for on in plan.supported.values()):  # a wall that holds nothing is not made
            ins[s] = prof.link_thickness + prof.layer_gap
    bottom, lt = layer_stack(layers, thick, prof.layer_gap, ins)
    top = float(bottom[-1] + lt[-1])
    wall_z = [(top + prof.layer_gap) if s == m else float(bottom[s] - prof.layer_gap - prof.link_thickness)
              for s in plan.walls]
    plan = dataclasses.replace(plan, wall_z=wall_z)
    xy_of = {s.name: s.xy for s in shafts}
    ext = {s.name: (int(L[s.carried].min()) * 4 + 2, int(L[s.carried].max()) * 4 + 2) for s in shafts}
    for n, on in plan.supported.items():  # a shaft runs from its parts to the walls holding it
        ext[n] = (min(ext[n][0], *(4 * k for k in on)), max(ext[n][1], *(4 * k for k in on)))
    cut_r = prof.pin_hole_radius + 0.5 * clearance
    used = sorted({int(i) for s in plan.walls for i in crossing[s]})
    cuts_all = dict(zip(used, _sweeps(paths[used], cut_r)))
    specs = []
    for s, z in zip(plan.walls, wall_z):
        held = [n for n, on in plan.supported.items() if s in on]
        through = [n for n, (a, b) in ext.items() if a <= 4 * s <= b]
        if not held:
            continue
        name = "bottom" if s == 0 else "top" if s == m else f"between_{s - 1}_{s}"
        specs += _pieces(name, [xy_of[n] for n in held], [xy_of[n] for n in through],
                         [cuts_all[i] for i in crossing[s]], z, prof, shapely)
    return WallPlan(plan, specs, ins, xy_of)


def _pieces(name: str, held: list, through: list, cuts: list, z: float, prof, shapely) -> list:
    """The wall in one slot: the hull of discs (bearing + link margin) around the shafts it holds,
    minus the areas the crossing pins sweep (with what their paths enclose), opened by half the
    profile's min wall, in pieces; each piece with a shaft is a ``WallSpec`` with a bearing for
    every shaft through it."""
    from mechhw.design import outlines
    from mechhw.fab.parts import WallSpec

    xy = np.array(held, float).reshape(-1, 2)
    disc = outlines.circle((0, 0), prof.bearing_radius + prof.link_margin, 64)
    region = shapely.Polygon(outlines.convex_hull((xy[:, None] + disc[None]).reshape(-1, 2)))
    if cuts:
        filled = [shapely.Polygon(g.exterior) for g in shapely.get_parts(shapely.union_all(cuts))]
        region = region.difference(shapely.union_all(filled))
        # an opening by half the min wall: no sliver thinner than the printer can make, and no
        # two boundaries touching at a point (which would not make a closed solid)
        r = 0.5 * prof.min_wall
        region = shapely.buffer(shapely.buffer(region, -r, quad_segs=4), r, quad_segs=4).intersection(region)
    region = shapely.set_precision(region, 1e-3)  # no vertices closer than an STL's float32 keeps apart
    out = []
    pieces = sorted(shapely.get_parts(region), key=lambda g: -g.area)
    for g in pieces:
        if not any(g.contains(shapely.Point(p)) for p in xy):
            continue
        bearings = np.array([p for p in through if g.intersects(shapely.Point(p).buffer(prof.bearing_radius))])
        holes = tuple(_ccw(np.asarray(r.coords)[:-1]) for r in g.interiors)
        label = name if not out else f"{name}.{len(out) + 1}"
        out.append(WallSpec(label, _ccw(np.asarray(g.exterior.coords)[:-1]), z, prof.link_thickness,
                            bearings.reshape(-1, 2), holes))
    return out


def _ccw(ring: np.ndarray) -> np.ndarray:
    """The ring (k, 2) counter-clockwise (manifold3d fills positive areas only)."""
    x, y = ring[:, 0], ring[:, 1]
    return ring if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) > 0 else ring[::-1].copy()


def body_plates(src, polys: dict, thick: dict, walls: list, top: float, prof) -> list:
    """A fixed character part (the body) as a plate above the stack and its top wall, with a
    bearing for every shaft that the top wall holds and that lies inside its outline."""
    from mechhw.fab.motion import pose_matrices
    from mechhw.fab.parts import WallSpec

    shapely = require("shapely", "sat")
    out = []
    up = [w for w in walls if w.name.split(".")[0] == "top"]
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
