"""An Assembly + a layer assignment + a print profile -> named printable parts and their placement.

Layers stack along the motion plane's normal (local z): layer k's thickness is that of
its thickest component, layers are ``layer_gap`` apart, layer 0's bottom is at z = 0,
and every component is centred in its layer (paper Sec. 6.2-6.4). A component's points'
own z coordinates are ignored: the layer decides its height.

Each component becomes one part of the same name: a gear (``GearShape``), an extruded
outline (``OutlineShape``), a mesh (``MeshShape``) or, by default, a link plate (the
convex hull of discs at its points). Every pin connection becomes a pin part
(``pin:a.P-b.Q``, head under the lower component) and a cap (``cap:...``, over the upper
one); a point-on-line connection becomes a pin riding in a slot of the guide component,
the slot as long as the travel over the given trajectory. Support walls (``WallSpec``)
are fixed parts with bearing holes, and holes where the pins crossing them move; a wall
between two layers takes room in the stack (``insert``), and the pins across it are longer.

A part's solid is in its print frame (on z = 0). ``Part.local`` (4, 4) maps the print
frame to its component's frame (or to the world for fixed parts); the part's placement
at a phase is ``pose(component state) @ local`` (``mechhw.fab.motion``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from mechhw.design.assembly import Assembly, Pin, PointOnLine
from mechhw.design.printing import PrintProfile
from mechhw.errors import FabricationError, require
from mechhw.fab import solids


@dataclasses.dataclass(frozen=True)
class GearShape:
    """A gear: tooth outline (k, 2) mm centred on its axis, which sits at the component's point ``centre``."""

    outline: np.ndarray
    centre: str
    bore_radius: float | None = None  # default: the profile's pin hole


@dataclasses.dataclass(frozen=True)
class OutlineShape:
    """Any closed outline (k, 2) mm in the component's local xy, extruded to its thickness."""

    outline: np.ndarray


@dataclasses.dataclass(frozen=True)
class MeshShape:
    """A closed triangle mesh in the component's local frame, mm: vertices (V, 3), faces (F, 3)."""

    vertices: np.ndarray
    faces: np.ndarray

    @classmethod
    def load(cls, path) -> "MeshShape":
        """Read a mesh file (STL, OBJ, PLY, 3MF, ... through trimesh), mm."""
        trimesh = require("trimesh", "fab")
        mesh = trimesh.load(Path(path), force="mesh")
        return cls(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))


@dataclasses.dataclass(frozen=True)
class WallSpec:
    """A support wall parallel to the motion plane: outline (k, 2) world mm, bottom z, thickness, shafts (h, 2),
    and ``cuts``: polygons (each (j, 2) world mm) cut out of it, where the pins crossing it move."""

    name: str
    outline: np.ndarray
    z: float
    thickness: float
    bearings: np.ndarray  # (h, 2) world xy of the shafts it holds
    cuts: tuple = ()


@dataclasses.dataclass
class Part:
    """One printable part: its solid in its print frame and where that frame sits."""

    name: str
    kind: str  # "link" | "gear" | "plate" | "body" | "pin" | "cap" | "wall"
    solid: object  # manifold3d.Manifold, mm, print frame
    component: str | None  # whose pose moves it; None: fixed in the world
    local: np.ndarray  # (4, 4) print frame -> component frame (or world)
    layer: int | None = None
    section: object | None = None  # manifold3d.CrossSection of a plate (print frame), for laser cutting
    thickness: float = 0.0


@dataclasses.dataclass
class PartSet:
    """Every part of a design, the layer stack and the warnings (thin walls) by part name."""

    parts: list[Part]
    layers: dict[str, int]  # component -> layer index
    layer_bottom: np.ndarray  # (m,) mm
    layer_thickness: np.ndarray  # (m,) mm
    profile: PrintProfile
    warnings: list[str]

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(name)

    def names(self) -> list[str]:
        return [p.name for p in self.parts]


def translation(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def layer_stack(layers: dict[str, int], thickness: dict[str, float], gap: float,
                insert=None) -> tuple[np.ndarray, np.ndarray]:
    """Bottom z (m,) and thickness (m,) of each layer, mm: thickest member, ``gap`` apart, from z = 0.

    ``insert`` (m,) mm: extra room under each layer (a support wall and its gap between layer
    k-1 and k: every layer from k up moves up by it); ``insert[0]`` must be 0."""
    m = max(layers.values()) + 1
    t = np.zeros(m)
    for name, k in layers.items():
        t[k] = max(t[k], thickness[name])
    if np.any(t <= 0):
        empty = np.flatnonzero(t <= 0).tolist()
        raise FabricationError(f"layer(s) {empty} hold no component: number the layers from 0 without gaps")
    bottom = np.concatenate([[0.0], np.cumsum(t + gap)[:-1]])
    if insert is not None:
        ins = np.asarray(insert, float)
        if ins.shape != (m,) or ins[0] != 0 or np.any(ins < 0):
            raise FabricationError(f"insert must be (m,) = ({m},) mm >= 0 with insert[0] = 0, got {ins.tolist()}")
        bottom = bottom + np.cumsum(ins)
    return bottom, t


def build_parts(assembly: Assembly, layers: dict[str, int], profile: PrintProfile, shapes: dict | None = None,
                thickness: dict[str, float] | None = None, walls=(), trajectory=None,
                skip: tuple[str, ...] = (), insert=None) -> PartSet:
    """Turn an assembly into parts (see the module doc).

    layers: component name -> layer index from 0 (every component not in ``skip``).
    shapes: component name -> GearShape | OutlineShape | MeshShape (default: a link).
    thickness: component name -> mm (default: the profile's link thickness; a mesh's own height).
    trajectory: a ``Trajectory`` of the assembly, needed only for point-on-line slots.
    insert: (m,) mm of room under each layer for the support walls between layers (``layer_stack``).
    """
    shapes = dict(shapes or {})
    comps = [c for c in assembly.components if c.name not in skip]
    missing = [c.name for c in comps if c.name not in layers]
    if missing:
        raise FabricationError(f"no layer for component(s) {', '.join(missing)}")
    if any((not isinstance(k, (int, np.integer))) or k < 0 for k in layers.values()):
        raise FabricationError("layer indices must be integers >= 0")
    layers = {c.name: int(layers[c.name]) for c in comps}
    meshes = {n: _mesh_solid(n, s) for n, s in shapes.items() if isinstance(s, MeshShape)}
    thick = {}
    for c in comps:
        if c.name in meshes:
            lo, hi = np.asarray(meshes[c.name].bounding_box()).reshape(2, 3)
            thick[c.name] = float(hi[2] - lo[2])
        else:
            thick[c.name] = float((thickness or {}).get(c.name, profile.link_thickness))
    bottom, lt = layer_stack(layers, thick, profile.layer_gap, insert)
    centre = {n: bottom[k] + lt[k] / 2 for n, k in layers.items()}
    z_lo = {n: centre[n] - thick[n] / 2 for n in layers}
    z_hi = {n: centre[n] + thick[n] / 2 for n in layers}

    holes: dict[str, list[tuple[np.ndarray, float]]] = {c.name: [] for c in comps}  # (xy, radius)
    slots: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {c.name: [] for c in comps}
    pins: list[tuple[str, str, np.ndarray, str, str]] = []  # (label, carrier, xy in carrier, lower, upper)
    refs: list[tuple[str, str]] = []  # the two point refs of each pin (coaxial pins are merged below)
    for k, conn in enumerate(assembly.connections):
        if not isinstance(conn, (Pin, PointOnLine)):
            continue
        a, b = conn.a.component, conn.b.component
        if a in skip or b in skip:
            continue
        label = f"{conn.a}-{conn.b}"
        axes = [conn.axis] if isinstance(conn, Pin) else ([conn.axis] if conn.lock_rotation else [])
        for ax in axes:
            ax = np.asarray(ax, float)
            if np.linalg.norm(ax[:2]) > 1e-9 * np.linalg.norm(ax):
                raise FabricationError(f"connection {label}: axis {ax.tolist()} is not normal to the motion plane; "
                                       "only planar layers are fabricated")
        if layers[a] == layers[b]:
            raise FabricationError(f"connection {label}: '{a}' and '{b}' are both on layer {layers[a]}; "
                                   "joined parts must be on different layers")
        pa = assembly.component(a).points[conn.a.point][:2]
        holes[a].append((pa, profile.pin_hole_radius))
        if isinstance(conn, Pin):
            holes[b].append((assembly.component(b).points[conn.b.point][:2], profile.pin_hole_radius))
        else:
            slots[b].append(_slot(assembly, conn, trajectory, label))
        lower, upper = (a, b) if layers[a] < layers[b] else (b, a)
        pins.append((label, a, pa, lower, upper))
        refs.append((str(conn.a), str(conn.b) if isinstance(conn, Pin) else f"slot:{label}"))

    pins = _merge_coaxial(pins, refs, layers)
    shafts = _shaft_axes(assembly, comps)
    for xy, members, _ in shafts:
        for n in members:
            holes[n].append((_world_to_local(assembly.component(n), xy), profile.bearing_radius))

    parts: list[Part] = []
    warnings: list[str] = []
    for c in comps:
        n = c.name
        local = translation(z=z_lo[n])
        shape = shapes.get(n)
        hole_polys = [solids.hole_polygons([xy], r, profile)[0] for xy, r in holes[n]]
        if isinstance(shape, GearShape):
            if shape.centre not in c.points:
                raise FabricationError(f"gear '{n}': component has no point '{shape.centre}'")
            cxy = c.points[shape.centre][:2]
            at_centre = [r for xy, r in holes[n] if np.linalg.norm(xy - cxy) <= 1e-6]
            bore = shape.bore_radius or max(at_centre, default=profile.pin_hole_radius)
            polys = [solids.hole_polygons([cxy], bore, profile)[0]]
            polys += [q for q, (xy, _) in zip(hole_polys, holes[n]) if np.linalg.norm(xy - cxy) > 1e-6]
            cs = solids.section(np.asarray(shape.outline, float) + cxy, polys)
            cs = _cut_slots(cs, slots[n], profile).translate((-cxy[0], -cxy[1]))
            kind, local = "gear", translation(cxy[0], cxy[1], z_lo[n])
        elif isinstance(shape, OutlineShape):
            cs = _cut_slots(solids.section(shape.outline, hole_polys), slots[n], profile)
            kind = "plate"
        elif isinstance(shape, MeshShape):
            solid = meshes[n]
            for xy, r in holes[n]:
                solid = solids.drill(solid, [xy], r, profile)
            lo = float(np.asarray(solid.bounding_box())[2])
            solid = solid.translate((0.0, 0.0, -lo))
            cs = solid.slice(thick[n] / 2)
            parts.append(Part(n, "body", solid, n, translation(z=z_lo[n]), layers[n], cs, thick[n]))
            _check_wall(parts[-1], profile, warnings)
            continue
        elif shape is not None:
            raise FabricationError(f"component '{n}': unknown shape {type(shape).__name__}")
        else:
            if not c.points:
                raise FabricationError(f"component '{n}' has no points to make a link from")
            pts = np.array([p[:2] for p in c.points.values()])
            ends = [e for s in slots[n] for e in s]
            pts = np.concatenate([pts, np.array(ends).reshape(-1, 2)])
            outer = solids.link_section(pts, [], profile)
            cs = _cut_slots(solids.subtract_holes(outer, hole_polys), slots[n], profile)
            kind = "link"
        parts.append(Part(n, kind, solids.extrude(cs, thick[n]), n, local, layers[n], cs, thick[n]))
        _check_wall(parts[-1], profile, warnings)

    ac, hh = profile.axial_clearance, profile.head_height
    for label, carrier, xy, lower, upper in pins:
        # the pin rides with the component that carries its point; heights are in that frame
        length = z_hi[upper] - z_lo[lower] + 2 * ac + hh
        z0 = z_lo[lower] - ac - hh
        parts.append(Part(f"pin:{label}", "pin", solids.pin(length, profile), carrier,
                          translation(xy[0], xy[1], z0), None, None, length + hh))
        parts.append(Part(f"cap:{label}", "cap", solids.cap(profile), carrier,
                          translation(xy[0], xy[1], z_hi[upper] + ac), None, None, hh))
    for xy, members, _ in shafts:
        # a shaft is fixed in the world; the parts on it (and the walls holding it) have bearing holes
        spans = [(z_lo[n], z_hi[n]) for n in members]
        spans += [(w.z, w.z + w.thickness) for w in walls
                  if len(w.bearings) and np.min(np.linalg.norm(np.asarray(w.bearings, float).reshape(-1, 2) - xy,
                                                               axis=1)) <= 1e-6]
        z0, z1 = min(a for a, _ in spans), max(b for _, b in spans)
        r = profile.shaft_diameter / 2
        head = profile.bearing_radius + profile.head_margin
        length = z1 - z0 + 2 * ac + hh
        label = "+".join(members)
        parts.append(Part(f"shaft:{label}", "pin", solids.pin(length, profile, r, head), None,
                          translation(xy[0], xy[1], z0 - ac - hh), None, None, length + hh))
        parts.append(Part(f"cap:{label}", "cap", solids.cap(profile, r, head), None,
                          translation(xy[0], xy[1], z1 + ac), None, None, hh))
    for w in walls:
        outline = np.asarray(w.outline, float)
        holes = solids.hole_polygons(w.bearings, profile.bearing_radius, profile) + [np.asarray(c, float) for c in w.cuts]
        cs = solids.section(outline, holes)
        parts.append(Part(f"wall:{w.name}", "wall", solids.extrude(cs, w.thickness), None, translation(z=w.z),
                          None, cs, float(w.thickness)))
        _check_wall(parts[-1], profile, warnings)
    names = [p.name for p in parts]
    dup = sorted({x for x in names if names.count(x) > 1})
    if dup:
        raise FabricationError(f"two parts would be named {dup[0]!r}")
    return PartSet(parts, layers, bottom, lt, profile, warnings)


def _merge_coaxial(pins, refs, layers: dict[str, int]):
    """One pin per group of pins sharing a point (three parts hinged at one point get one
    pin through all three, from the lowest layer to the highest), labels joined by ``+``."""
    parent = list(range(len(pins)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    seen: dict[str, int] = {}
    for i, pair in enumerate(refs):
        for r in pair:
            if r in seen:
                parent[find(i)] = find(seen[r])
            else:
                seen[r] = i
    groups: dict[int, list[int]] = {}
    for i in range(len(pins)):
        groups.setdefault(find(i), []).append(i)
    out = []
    for members in groups.values():
        if len(members) == 1:
            out.append(pins[members[0]])
            continue
        comps = {c for i in members for c in pins[i][3:]}
        lower = min(comps, key=lambda c: layers[c])
        upper = max(comps, key=lambda c: layers[c])
        label, carrier, xy = "+".join(pins[i][0] for i in members), pins[members[0]][1], pins[members[0]][2]
        out.append((label, carrier, xy, lower, upper))
    return out


def _world_to_local(comp, xy) -> np.ndarray:
    """World xy (2,) -> the component's local xy at its drawn pose (planar: rotation alpha about z)."""
    from mechhw.fab.motion import pose_matrices

    P = pose_matrices(np.concatenate([comp.position, comp.euler]))
    return (np.linalg.inv(P) @ np.array([xy[0], xy[1], comp.position[2], 1.0]))[:2]


def _shaft_axes(assembly: Assembly, comps) -> list[tuple[np.ndarray, list[str], tuple[float, float]]]:
    """Fixed axes (world xy) of the components that turn in place (``fixed`` with a free phase).

    Components on one axis share one shaft; a fixed component with a point on the axis
    holds it (it gets a bearing hole, the shaft spans it). Returns (xy, members, unused) per axis.
    """
    from mechhw.design.assembly import Fixed

    conns = assembly.all_connections()
    free = [c.component for c in conns if isinstance(c, Fixed) and c.free_phase]
    held = {c.component for c in conns if isinstance(c, Fixed) and not c.free_phase}
    names = {c.name for c in comps}
    axes: list[tuple[np.ndarray, list[str], tuple[float, float]]] = []
    for n in free:
        if n not in names:
            continue
        xy = assembly.component(n).position[:2]
        for ax in axes:
            if np.linalg.norm(ax[0] - xy) <= 1e-6:
                ax[1].append(n)
                break
        else:
            axes.append((xy.copy(), [n], (0.0, 0.0)))
    for n in sorted(held & names):  # a fixed part with a point on the axis holds the shaft
        comp = assembly.component(n)
        for ax in axes:
            if any(np.linalg.norm(_local_to_world(comp, p) - ax[0]) <= 1e-6 for p in comp.points.values()):
                ax[1].append(n)
    return axes


def _local_to_world(comp, p) -> np.ndarray:
    from mechhw.fab.motion import pose_matrices

    P = pose_matrices(np.concatenate([comp.position, comp.euler]))
    return (P @ np.append(p, 1.0))[:2]


def _mesh_solid(name: str, shape: MeshShape):
    try:
        return solids.from_mesh(shape.vertices, shape.faces)
    except ValueError as e:
        raise FabricationError(f"body part '{name}': {e}") from None


def _check_wall(part: Part, profile: PrintProfile, warnings: list[str]) -> None:
    """Append a warning naming ``part`` when it is thinner than the profile's min wall."""
    if part.thickness < profile.min_wall:
        warnings.append(f"{part.name}: {part.thickness:.2f} mm thick, under min_wall {profile.min_wall} mm")
    if part.section is not None:
        w = solids.min_wall(part.section)
        if w < profile.min_wall:
            warnings.append(f"{part.name}: a wall of {w:.2f} mm around a hole, under min_wall {profile.min_wall} mm")


def _slot(assembly: Assembly, conn: PointOnLine, trajectory, label: str) -> tuple[np.ndarray, np.ndarray]:
    """Both ends (2,) (2,) in the guide's frame of the travel of ``conn.a`` along the guide line."""
    if trajectory is None:
        raise FabricationError(f"connection {label}: a slider's slot needs the trajectory (pass trajectory=)")
    from mechhw.fab.motion import pose_matrices

    m = trajectory.model
    ia, ib = m.comp_names.index(conn.a.component), m.comp_names.index(conn.b.component)
    Pa = pose_matrices(trajectory.states[:, ia])  # (T, 4, 4)
    Pb = pose_matrices(trajectory.states[:, ib])
    pa = np.append(assembly.component(conn.a.component).points[conn.a.point], 1.0)
    world = Pa @ pa  # (T, 4)
    in_b = np.einsum("tij,tj->ti", np.linalg.inv(Pb), world)[:, :2]
    origin = assembly.component(conn.b.component).points[conn.b.point][:2]
    d = np.asarray(conn.direction, float)[:2]
    d = d / np.linalg.norm(d)
    s = (in_b - origin) @ d
    return origin + _peak(-s) * -1 * d, origin + _peak(s) * d


def _peak(s: np.ndarray) -> float:
    """Largest value of a smooth periodic sampled signal (T,): the parabola through the top sample
    and its neighbours, so the slot is not cut short between samples."""
    i = int(np.argmax(s))
    a, b, c = s[i - 1], s[i], s[(i + 1) % len(s)]
    den = 2 * b - a - c
    return float(b + (c - a) ** 2 / (8 * den)) if den > 0 else float(b)


def _cut_slots(cs, slots, profile: PrintProfile, shift=(0.0, 0.0)):
    """``cs`` minus a stadium slot (width: twice the pin hole radius) for each (end, end) pair."""
    if not slots:
        return cs
    r = profile.pin_hole_radius
    n = solids.segments(r, profile)
    tools = []
    for e0, e1 in slots:
        pts = np.concatenate([solids.circle(np.asarray(e) + shift, r, n, outside=True) for e in (e0, e1)])
        tools.append(solids.m3().CrossSection.hull_points(np.ascontiguousarray(pts)))
    return solids.m3().CrossSection.batch_boolean([cs, *tools], solids.m3().OpType.Subtract)
