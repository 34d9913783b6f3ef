"""Write a design Assembly as a MuJoCo model (MJCF XML text), in SI units.

The assembly is solved at phase 0 and that pose becomes the MuJoCo reference
configuration (``qpos0 = 0`` for every joint), so each hinge angle is the change of its
body's angle from phase 0. Lengths go from mm to m, inertias from kg mm^2 to kg m^2.

Structure:

* components held by a ``fixed`` connection are static bodies of the world;
* a spanning tree of the connection graph, rooted at the world, gives the joints:
  a shaft (``fixed`` with ``free_phase``) is a hinge about the body's local z through its
  origin; a ``pin`` is a hinge about the pin axis at the pin point; a ``point_on_line`` is a
  slide along the line plus, unless ``lock_rotation``, a hinge about its ``axis`` at the
  point; two pins between the same pair weld it (no joint); two point-on-line connections
  between the same pair (or one with ``lock_rotation``) make a slide only;
* every pin left out of the tree closes a loop: one ``<connect>`` at the pin point for a
  planar assembly, two (at the point and 10 mm along the axis) otherwise; a point_on_line
  left out gets a massless carriage sliding on its line, joined to the point by a
  ``<connect>`` (a ``<weld>`` with ``lock_rotation``);
* every ``phase`` connection is ``<joint joint1 joint2 polycoef="0 ratio 0 0 0">`` between
  the two gears' hinges (both must turn about their own z relative to the world); a
  non-circular pair gets its slope at phase 0 there, and its whole profile over one turn in
  ``<custom><numeric name="mechhw_profile_phaseK">`` (``_profile_table``), from which
  ``drivers.sim.world.World`` re-linearizes the coupling at the current angle before every step;
* the driver's hinge is the crank joint, with a ``<motor>`` on it, its axis turned so that
  its angle increases with the driver's phase; ``<custom>`` records its name and ratio.

MuJoCo's equality constraints are soft; ``solref``/``solimp`` are tightened and the
timestep is small so the loops stay closed to micrometres (docs/mujoco.md measures it).
Contacts are disabled: the parts of a linkage overlap in projection by design.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np

from mechhw.design.assembly import Assembly, Driver, Fixed, Phase, Pin, PointOnLine
from mechhw.design.model import compile_assembly, euler_matrix
from mechhw.design.solver import simulate
from mechhw.errors import AssemblyError

MM = 1e-3  # m per mm
WORLD = -1  # node index of the world in the connection graph
CRANK_MOTOR = "crank_motor"
PROFILE_PREFIX = "mechhw_profile_"  # <numeric> of a non-circular coupling: see _profile_table


@dataclasses.dataclass
class MjcfOptions:
    """Simulation settings written into the model (SI units)."""

    timestep: float = 5e-4  # s (2 kHz)
    solref: tuple[float, float] = (2e-3, 1.0)  # equality time constant s, damping ratio
    solimp: tuple[float, ...] = (0.9999, 0.9999, 1e-4, 0.5, 2.0)
    min_mass: float = 1e-6  # kg, given to massless moving bodies (MuJoCo needs mass > 0)
    min_inertia: float = 1e-12  # kg m^2, floor of each principal moment
    axis_offset_mm: float = 10.0  # second connect point along a spatial pin's axis
    sliders_first: bool = True  # grow the tree through point_on_line before pins
    profile_samples: int = 720  # samples over one turn of a non-circular pair's profile


@dataclasses.dataclass
class MjcfModel:
    """An exported model: the XML text and what a plant needs to drive it."""

    xml: str
    crank_joint: str  # hinge of the driver's component
    driver_ratio: float  # design input revolutions = crank joint revolutions / ratio
    joints: dict[str, list[str]]  # component -> its joint names, in tree order
    loops: list[str]  # labels of the connections closed by <connect>
    couplings: list[str]  # labels of the phase connections written as joint equalities
    floored_mass: list[str]  # components given MjcfOptions.min_mass
    noncircular: list[str] = dataclasses.field(default_factory=list)  # couplings with a profile in <custom>


def _label(c, k: int) -> str:
    """``pin#2 crank.B-coupler.B``: the connection's kind, index and ends, for messages."""
    if isinstance(c, (Pin, PointOnLine)):
        return f"{'pin' if isinstance(c, Pin) else 'point_on_line'}#{k} {c.a}-{c.b}"
    if isinstance(c, Phase):
        return f"phase#{k} {c.a}-{c.b}"
    return f"{type(c).__name__.lower()}#{k} {c.component}"


def _fmt(v) -> str:
    """Numbers as MJCF text; rounding noise below 1e-15 written as 0."""
    return " ".join(f"{(0.0 if abs(float(x)) < 1e-15 else float(x)) + 0.0:.12g}" for x in np.atleast_1d(v))


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _principal(inertia: np.ndarray, floor: float) -> np.ndarray:
    """Principal moments (3,) kg m^2 made valid for MuJoCo: each >= floor and every pair
    summing to at least the third. A flat part given only its moment about z, [0, 0, Izz],
    becomes the lamina [Izz/2, Izz/2, Izz]; for motion about z alone the others never act."""
    I = np.maximum(np.asarray(inertia, float), floor)
    for _ in range(2):
        for k in range(3):
            others = [I[j] for j in range(3) if j != k]
            # short of I[k] (1 + 1e-9): a margin so the 12-digit MJCF text still passes MuJoCo's
            # strict A + B >= C, even for a lamina given exactly [Izz/2, Izz/2, Izz]
            short = I[k] * (1 + 1e-9) - sum(others)
            if short > 0:
                for j in range(3):
                    if j != k:
                        I[j] += short / 2
    return I


@dataclasses.dataclass
class _Edge:
    kind: str  # "shaft", "pin", "pol"
    conns: list  # the connections of this pair (shaft: [Fixed])
    labels: list[str]
    a: int  # component indices (b may be WORLD for a shaft)
    b: int


def _tree_joint(edge: _Edge, child: int, names: list[str], R: list, T: list, local) -> list[dict]:
    """Joint specs for ``child`` reached through ``edge``: pos (m), axis, type, in child frame."""
    Rc = R[child]
    if edge.kind == "shaft":
        return [dict(type="hinge", pos=np.zeros(3), axis=np.array([0.0, 0.0, 1.0]))]
    if edge.kind == "pin":
        if len(edge.conns) == 2:
            return []  # two pins between one pair weld it
        if len(edge.conns) != 1:
            raise AssemblyError(f"mjcf export: {', '.join(edge.labels)}: more than two pins between one pair")
        pin = edge.conns[0]
        ref = pin.a if pin.a.component == names[child] else pin.b
        axis = pin.axis / np.linalg.norm(pin.axis)
        return [dict(type="hinge", pos=local(ref) * MM, axis=axis)]
    pols = [c for c in edge.conns if isinstance(c, PointOnLine)]
    if len(pols) != len(edge.conns) or len(pols) > 2:
        raise AssemblyError(f"mjcf export: {', '.join(edge.labels)}: this mix of connections between one "
                            "pair is not supported")
    pol = pols[0]
    line_comp = names.index(pol.b.component)
    d_world = R[line_comp] @ (pol.direction / np.linalg.norm(pol.direction))
    joints = [dict(type="slide", pos=np.zeros(3), axis=Rc.T @ d_world)]
    if len(pols) == 1 and not pol.lock_rotation:
        pa = names.index(pol.a.component)
        p_world = T[pa] + R[pa] @ local(pol.a)
        axis_world = R[pa] @ (pol.axis / np.linalg.norm(pol.axis))
        hinge = dict(type="hinge", pos=Rc.T @ (p_world - T[child]) * MM, axis=Rc.T @ axis_world)
        # MuJoCo applies a body's joints in order, each about the frame the earlier ones left.
        # The point's component slides along the parent's line, then turns about the point;
        # the line's component must turn about the (parent's) point first, then slide along
        # its own, turned line: sliding first would carry the pivot off the point.
        joints = joints + [hinge] if child == pa else [hinge] + joints
    return joints


def assembly_to_mjcf(asm: Assembly, options: MjcfOptions | None = None) -> MjcfModel:
    """Export ``asm`` (mm, kg, rad) as MJCF text in m, kg, s (raises AssemblyError)."""
    o = options or MjcfOptions()
    model = compile_assembly(asm)
    S0 = simulate(model, phases=[0.0]).states[0]  # (N, 6) mm, rad: the reference pose
    names = model.comp_names
    n = len(names)
    idx = {c: i for i, c in enumerate(names)}
    R = [euler_matrix(*S0[i, 3:]) for i in range(n)]
    T = [S0[i, :3] for i in range(n)]

    def local(ref):
        return asm.component(ref.component).points[ref.point]

    conns = asm.all_connections()
    labels = [_label(c, k) for k, c in enumerate(conns)]
    static = {idx[c.component] for c in conns if isinstance(c, Fixed) and not c.free_phase}
    shafts = [(k, c) for k, c in enumerate(conns) if isinstance(c, Fixed) and c.free_phase]
    node = {i: (WORLD if i in static else i) for i in range(n)}

    # structural edges, grouped by pair of graph nodes
    edges: list[_Edge] = [_Edge("shaft", [c], [labels[k]], idx[c.component], WORLD) for k, c in shafts]
    groups: dict[tuple, _Edge] = {}
    for k, c in enumerate(conns):
        if isinstance(c, (Pin, PointOnLine)):
            a, b = idx[c.a.component], idx[c.b.component]
            key = tuple(sorted((node[a], node[b])))
            if key[0] == key[1]:
                continue  # between two static bodies
            kind = "pin" if isinstance(c, Pin) else "pol"
            g = groups.setdefault((key, kind), _Edge(kind, [], [], a, b))
            g.conns.append(c)
            g.labels.append(labels[k])
    edges += list(groups.values())

    # spanning tree from the world: shafts first, then sliders, then pins (file order)
    parent: dict[int, tuple[int, _Edge]] = {}
    reached = {WORLD}
    rank = {"shaft": 0, "pol": 1 if o.sliders_first else 3, "pin": 2}
    order = []
    while True:
        best = None
        for e in edges:
            ends = (node[e.a], WORLD if e.b == WORLD else node[e.b])
            if (ends[0] in reached) == (ends[1] in reached):
                continue
            child = ends[1] if ends[0] in reached else ends[0]
            par = ends[0] if child == ends[1] else ends[1]
            if best is None or rank[e.kind] < rank[best[2].kind]:
                best = (child, par, e)
        if best is None:
            break
        child, par, e = best
        parent[child] = (par, e)
        reached.add(child)
        order.append(child)
    tree_edges = {id(e) for _, e in parent.values()}
    free = [names[i] for i in range(n) if node[i] != WORLD and i not in reached]
    if free:
        raise AssemblyError(f"mjcf export: not connected to the ground: {', '.join(free)}")

    joint_names: dict[str, list[str]] = {c: [] for c in names}
    joint_specs: dict[int, list[dict]] = {}
    for child in order:
        par, e = parent[child]
        specs = _tree_joint(e, child, names, R, T, local)
        for k, s in enumerate(specs):
            s["name"] = f"{names[child]}_{s['type']}" + (f"{k}" if k else "")
            joint_names[names[child]].append(s["name"])
        joint_specs[child] = specs

    # the driver's hinge
    drivers = [c for c in conns if isinstance(c, Driver)]
    if len(drivers) != 1:
        raise AssemblyError(f"mjcf export: needs exactly one driver, has {len(drivers)}")
    drv = drivers[0]
    dc = idx[drv.component]
    crank = _world_hinge(dc, parent, joint_specs, names, "driver")
    if drv.ratio == 0:
        raise AssemblyError("mjcf export: driver ratio is 0")

    # phase couplings (a non-circular pair: its profile sampled over one turn of b)
    couplings = []
    eq_joint = []
    for k, c in enumerate(conns):
        if isinstance(c, Phase):
            ja = _world_hinge(idx[c.a], parent, joint_specs, names, labels[k])
            jb = _world_hinge(idx[c.b], parent, joint_specs, names, labels[k])
            table, slope = None, float(c.ratio)
            if c.profile is not None:
                table, slope = _profile_table(c.profile, float(S0[idx[c.b], 5]), labels[k], o.profile_samples)
            eq_joint.append((labels[k], ja["name"], jb["name"], slope, table))
            couplings.append(labels[k])

    # loop closures: pins and sliders left out of the tree
    loops, connects, sliders = [], [], []
    for e in edges:
        if id(e) in tree_edges or e.kind == "shaft":
            continue
        if e.kind == "pol":
            for pol, lab in zip(e.conns, e.labels):
                sliders.append(_cut_slider(pol, lab, len(sliders), names, R, T, local))
                loops.append(lab)
            continue
        for pin, lab in zip(e.conns, e.labels):
            a = idx[pin.a.component]
            pw = T[a] + R[a] @ local(pin.a)
            pts = [pw]
            if not model.planar:
                pts.append(pw + R[a] @ (pin.axis / np.linalg.norm(pin.axis)) * o.axis_offset_mm)
            for q in pts:
                connects.append((lab, pin.a.component, pin.b.component, R[a].T @ (q - T[a]) * MM))
            loops.append(lab)

    # --- XML ---------------------------------------------------------------------------
    root = ET.Element("mujoco", model=asm.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    opt = ET.SubElement(root, "option", timestep=_fmt(o.timestep), gravity=_fmt(asm.gravity),
                        integrator="implicitfast", solver="Newton", iterations="100", tolerance="1e-12",
                        jacobian="dense")
    ET.SubElement(opt, "flag", contact="disable")
    custom = ET.SubElement(root, "custom")
    ET.SubElement(custom, "text", name="mechhw_crank_joint", data=crank["name"])
    ET.SubElement(custom, "numeric", name="mechhw_driver_ratio", data=_fmt(drv.ratio))
    world = ET.SubElement(root, "worldbody")
    elems = {WORLD: world}
    floored = []

    def body_xml(i, parent_el, Tp, Rp):
        Rrel = Rp.T @ R[i]
        b = ET.SubElement(parent_el, "body", name=names[i], pos=_fmt(Rp.T @ (T[i] - Tp) * MM), quat=_fmt(_quat(Rrel)))
        return b

    for i in sorted(static):
        elems[i] = body_xml(i, world, np.zeros(3), np.eye(3))
    poses = {WORLD: (np.zeros(3), np.eye(3))}
    for child in order:
        par, _ = parent[child]
        Tp, Rp = poses[par]
        el = body_xml(child, elems[par], Tp, Rp)
        elems[child] = el
        poses[child] = (T[child], R[child])
        for s in joint_specs[child]:
            axis = s["axis"] / np.linalg.norm(s["axis"])
            ET.SubElement(el, "joint", name=s["name"], type=s["type"], pos=_fmt(s["pos"]), axis=_fmt(axis))
        comp = asm.components[child]
        mass = float(comp.mass)
        if mass <= 0:
            mass = o.min_mass
            floored.append(names[child])
        inertia = np.zeros(3) if comp.inertia is None else np.broadcast_to(comp.inertia, 3)
        ET.SubElement(el, "inertial", pos=_fmt(comp.centre_of_mass() * MM), mass=_fmt(mass),
                      diaginertia=_fmt(_principal(inertia * MM * MM, o.min_inertia)))
    for sl in sliders:  # a massless carriage on the line, joined to the sliding point
        b = ET.SubElement(elems[names.index(sl["line"])], "body", name=sl["name"], pos=_fmt(sl["pos"]))
        for j in sl["joints"]:
            ET.SubElement(b, "joint", name=f"{sl['name']}_{j['type']}", type=j["type"], axis=_fmt(j["axis"]))
        ET.SubElement(b, "inertial", pos="0 0 0", mass=_fmt(o.min_mass), diaginertia=_fmt([o.min_inertia] * 3))
        floored.append(sl["name"])
    for i in range(n):
        _geoms(asm.components[i], elems[i])
    for m in asm.markers:
        ET.SubElement(elems[idx[m.point.component]], "site", name=f"marker_{m.name}",
                      pos=_fmt(local(m.point) * MM), size="0.001")
    eq = ET.SubElement(root, "equality")
    sr, si = _fmt(o.solref), _fmt(o.solimp)
    for k, (lab, b1, b2, anchor) in enumerate(connects):
        ET.SubElement(eq, "connect", name=f"loop{k}", body1=b1, body2=b2, anchor=_fmt(anchor), solref=sr, solimp=si)
    for sl in sliders:
        kind = "weld" if sl["lock"] else "connect"
        extra = {} if sl["lock"] else {"anchor": "0 0 0"}
        ET.SubElement(eq, kind, name=sl["name"], body1=sl["name"], body2=sl["point"], solref=sr, solimp=si, **extra)
    for k, (lab, ja, jb, ratio, table) in enumerate(eq_joint):
        ET.SubElement(eq, "joint", name=f"phase{k}", joint1=ja, joint2=jb, polycoef=_fmt([0, ratio, 0, 0, 0]),
                      solref=sr, solimp=si)
        if table is not None:
            ET.SubElement(custom, "numeric", name=f"{PROFILE_PREFIX}phase{k}", data=_fmt(table))
    if not len(eq):
        root.remove(eq)
    act = ET.SubElement(root, "actuator")
    ET.SubElement(act, "motor", name=CRANK_MOTOR, joint=crank["name"], gear="1")
    ET.indent(root)
    xml = ET.tostring(root, encoding="unicode") + "\n"
    return MjcfModel(xml, crank["name"], float(drv.ratio), {k: v for k, v in joint_names.items() if v},
                     loops, couplings, floored, [e[0] for e in eq_joint if e[4] is not None])


def _cut_slider(pol: PointOnLine, label: str, k: int, names, R, T, local) -> dict:
    """A point_on_line that closes a loop: a carriage body on the line's component (a slide
    along the line, plus a hinge about ``axis`` with ``lock_rotation``), joined to the sliding
    component by a connect (point) or, locked, a weld."""
    b, a = names.index(pol.b.component), names.index(pol.a.component)
    pw = T[a] + R[a] @ local(pol.a)
    joints = [dict(type="slide", axis=pol.direction / np.linalg.norm(pol.direction))]
    if pol.lock_rotation:
        joints.append(dict(type="hinge", axis=pol.axis / np.linalg.norm(pol.axis)))
    return dict(name=f"slider{k}", line=pol.b.component, point=pol.a.component, lock=bool(pol.lock_rotation),
                pos=R[b].T @ (pw - T[b]) * MM, joints=joints, label=label)


def _profile_table(profile, alpha_b0: float, label: str, n: int) -> tuple[np.ndarray, float]:
    """A non-circular pair's ``theta_a = g(theta_b)`` (hinge angles from phase 0, rad) as
    numbers (n + 1,) ``[k, p_0 .. p_{n-1}]``, where g = k theta + p(theta) with p periodic
    over one turn, sampled at theta = 2 pi j / n (p_0 = 0); and g'(0).

    ``profile(alpha_b) -> (f, df)`` rad; raises AssemblyError unless one turn of b turns a by
    a whole number of turns k (a gear pair's profile)."""
    two_pi = 2 * np.pi
    th = two_pi * np.arange(n) / n
    f, df = (np.asarray(v, float) for v in profile(alpha_b0 + np.concatenate([th, th + two_pi])))
    drift = (f[n:] - f[:n]) / two_pi
    k = float(np.round(drift[0]))
    if k == 0 or np.max(np.abs(drift - k)) > 1e-9:
        raise AssemblyError(f"mjcf export: {label}: the non-circular profile does not turn a by a whole number of "
                            f"turns per turn of b (drift {drift.min():.6g} .. {drift.max():.6g} turns)")
    g = f[:n] - f[0]
    return np.concatenate([[k], g - k * th]), float(df[0])


def _world_hinge(i: int, parent, joint_specs, names, what: str) -> dict:
    """The single hinge of component ``i`` relative to the world (raises AssemblyError)."""
    specs = joint_specs.get(i, [])
    if i not in parent or parent[i][0] != WORLD or len(specs) != 1 or specs[0]["type"] != "hinge":
        raise AssemblyError(f"mjcf export: {what}: component '{names[i]}' must turn on a shaft or on a pin "
                            "to a fixed component")
    ax = specs[0]["axis"] / np.linalg.norm(specs[0]["axis"])
    if abs(abs(ax[2]) - 1.0) > 1e-9:
        raise AssemblyError(f"mjcf export: {what}: component '{names[i]}' must turn about its own z axis")
    if ax[2] < 0:
        specs[0]["axis"] = -specs[0]["axis"]
    return specs[0]


def _geoms(comp, el) -> None:
    """Massless capsules from the component's first point to each other point, for viewers."""
    pts = list(comp.points.values())
    if len(pts) < 2:
        return
    for q in pts[1:]:
        if np.linalg.norm(q - pts[0]) > 1e-9:
            ET.SubElement(el, "geom", type="capsule", size="0.001", fromto=_fmt(np.concatenate([pts[0], q]) * MM),
                          mass="0", contype="0", conaffinity="0", rgba="0.6 0.6 0.7 1")
