"""A designed character's drive train and its one Assembly (paper Sec. 1 step 4, Sec. 6.1).

Planes (z, mm; ``h`` = the character's face width): the mechanisms at ``layer * h`` (layer 0, 1,
... so that no two mechanisms' gears overlap), the gear train at ``-h``, non-circular timing
pairs at ``-2h`` and below. Every driving gear (a mechanism's gear 1) turns at +1 rev per input
rev: it is joined to the train by a shaft gear on its own axis in the train plane, meshing through
idlers with the input gear or with an earlier mechanism's shaft gear (``gears.train.GearTrain``,
nearest first). A timed curve's gear 1 instead sits on the shaft of the output gear of a
non-circular pair whose driver turns at -1 on an auxiliary shaft of the train, so the mechanism
runs at phase ``phase0 + f(t)``. In the assembly that output gear's Phase connection refers to
the input gear (the file form of a profile is an increasing map; its physical mate turns the other
way), with ``meshes_with`` in the gear list naming the real contact.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from mechhw.design import mechanisms as mech
from mechhw.design.assembly import Assembly, Component, Driver, Fixed, Marker, Phase, Pin, PointRef
from mechhw.design.character import (
    Character,
    CurveDesign,
    DesignError,
    chains,
    design_curve,
    mechanism_builder,
    part_component,
)
from mechhw.errors import GearError

EXTRA_PLANE = 11  # a chain that finds no room in the train plane goes to -(1 + 11 + k) h
NC_DISTANCE_TEETH = 48
TIMING_HARMONICS = 2  # a timed curve's phase profile: its mean plus this many harmonics ...
TIMING_SAMPLES = 24  # ... sampled here for the non-circular pair  # a timing pair's centre distance: that many modules / 2 (two ~24-tooth gears)


@dataclasses.dataclass
class Design:
    """A designed character: per-curve mechanisms, every gear (dicts as in design.json), one Assembly."""

    character: Character
    curves: list  # CurveDesign per actuation
    gears: list  # dicts: name, teeth, module, center, axis, meshes_with, shaft, omega, role, radius
    assembly: Assembly
    seconds: dict  # stage -> s


def timing_profile(cd: CurveDesign, phases, harmonics: int = TIMING_HARMONICS) -> None:
    """The phase profile input -> mechanism phase that meets the curve's timing (sets cd.profile, cd.phase0).

    ``phases`` (m,) rev: the mechanism phase each target point was fitted at (its arc-length phase
    plus the fit's shift); the profile maps each point's wanted input phase to it."""
    from mechhw.design.gears.noncircular import PhaseProfile
    from mechhw.errors import ProfileError

    act = cd.actuation
    t = np.mod(np.asarray(act.phases, float), 1.0)
    order = np.argsort(t, kind="stable")
    t, u = t[order], np.unwrap(2 * np.pi * np.asarray(phases, float)[order]) / (2 * np.pi)
    if u[-1] < u[0]:
        raise DesignError(f"actuation {act.name!r}: the fitted mechanism passes the curve's points against "
                          "their timing order; cannot time it with a gear pair")
    g = u - t  # periodic part (the fit's phases wrap once per cycle): a few harmonics, least squares
    k = np.arange(1, harmonics + 1)
    basis = lambda x: np.concatenate([np.ones((len(x), 1)), np.cos(2 * np.pi * np.outer(x, k)),
                                      np.sin(2 * np.pi * np.outer(x, k))], 1)
    coef = np.linalg.lstsq(basis(t), g, rcond=None)[0]
    ts = (np.arange(TIMING_SAMPLES) + 0.5) / TIMING_SAMPLES
    g0 = float((basis(np.zeros(1)) @ coef)[0])
    gs = basis(ts) @ coef - g0
    try:
        cd.profile = PhaseProfile(ts, ts + gs)
    except ProfileError as e:
        raise DesignError(f"actuation {act.name!r}: its timing needs a phase profile that {e.message}") from None
    cd.phase0 = float(g0)


def place_layers(designs: list, module: float) -> None:
    """Give each mechanism the lowest layer (0, 1, ...) where its gears overlap no other mechanism's."""
    for i, cd in enumerate(designs):
        mine = list(cd.gears.values())
        layer = 0
        while any(_overlap(mine, list(o.gears.values()), module) for o in designs[:i] if o.layer == layer):
            layer += 1
        cd.layer = layer


def _overlap(a, b, module) -> bool:
    for ca, za in a:
        for cb, zb in b:
            if np.hypot(*(ca - cb)) < module * (za + zb) / 2 + 2 * module + 1.0:
                return True
    return False


def _disc(name, centre, radius, z, mass_scale=1.0) -> Component:
    m = float(mech.PLA_DENSITY * mech.GEAR_THICKNESS * math.pi * radius ** 2)
    return Component(name, points={"O": np.zeros(3), "pitch": np.array([radius, 0.0, 0.0])},
                     position=np.array([centre[0], centre[1], z], float), mass=m, com=np.zeros(3),
                     inertia=_cylinder_inertia(m, radius, mech.GEAR_THICKNESS))


def _cylinder_inertia(mass: float, radius: float, thickness: float) -> np.ndarray:
    """Principal moments (3,) kg mm^2 of a solid cylinder (mass kg, radius and thickness mm) about
    its centre, axis along z; the thickness term keeps Ixx + Iyy > Izz strictly (MuJoCo checks it)."""
    side = mass * (3.0 * radius ** 2 + thickness ** 2) / 12.0
    return np.array([side, side, 0.5 * mass * radius ** 2])


def _safe(name: str) -> str:
    if "~" in name:
        left, rest = name.split("~", 1)
        return f"{_safe(left)}_idler{rest.rsplit('#', 1)[-1]}"
    return name.replace(">", "_to_")


def _nc_pair(cd: CurveDesign, module: float):
    from mechhw.design.gears.noncircular import NoncircularPair
    from mechhw.errors import ProfileError

    # the smallest centre distance whose pitch curves take the teeth; failing every one, a gentler
    # profile (fewer harmonics of the wanted timing) is tried
    for harmonics in range(TIMING_HARMONICS, 0, -1):
        if harmonics < TIMING_HARMONICS and cd.fit_phases is not None:
            timing_profile(cd, cd.fit_phases, harmonics)
        for scale in (1.0, 1.5, 2.0, 3.0, 4.0):
            pair = NoncircularPair(cd.profile, scale * module * NC_DISTANCE_TEETH / 2)
            try:
                n, m = pair.fit_teeth(module=module)
                break
            except ProfileError as e:
                err = e
        else:
            continue
        break
    else:
        raise DesignError(f"actuation {cd.actuation.name!r}: its timing pair cannot be made: {err}") from None
    r1, r2 = pair.radii(np.linspace(0, 1, 721))
    return pair, n, m, float(r1.max()), float(r2.max())


def connect(ch: Character, designs: list) -> tuple[list, dict]:
    """Gear train from the input to every driving gear: (gear dicts, timing pairs by actuation).

    Every driving shaft's train-plane gear is placed first, so each chain's idlers keep clear of
    the shafts connected after it. A shaft gear that would overlap one placed before it, or a
    chain that finds no room, goes to a plane of its own, joined by a shaft to the nearest hub."""
    from mechhw.design.gears.train import GearTrain

    h, m = ch.face_width, ch.module
    zt = -h
    gt = GearTrain(module=m, face_width=h, min_teeth=17, clearance=1.0)
    gt.add_gear("input", (*ch.input, zt), 1, teeth=ch.input_teeth)
    r_hub = m * ch.input_teeth / 2
    timing, nc_planes, nodes, own = {}, [], {}, set()
    for cd in [cd for cd in designs if cd.profile is None] + [cd for cd in designs if cd.profile is not None]:
        a = cd.actuation.name
        c1, z1 = cd.gears[f"{a}_gear1"]
        if cd.profile is None:  # gear 1 and, on its shaft, the train-plane gear
            gt.add_gear(f"{a}_gear1", (*c1, cd.layer * h), 1, teeth=z1)
            xy, name, omega = c1, f"{a}_shaft", 1
        else:  # timing: the driver of the non-circular pair on an auxiliary shaft turning at -1
            pair, n, mnc, r1max, r2max = _nc_pair(cd, m)
            xy = _aux_position(c1, pair.distance, gt, ch.input, cd.gearbox, r1max + m)
            k = 0
            while any(_nc_clash(xy, c1, r1max, r2max, o, mnc) for o in nc_planes if o[0] == k):
                k += 1
            nc_planes.append((k, xy, c1, r1max, r2max))
            name, omega = f"{a}_timing_shaft", -1
            timing[a] = dict(pair=pair, teeth=n, module=mnc, driver_xy=xy, z=-2 * h - k * h, driver_shaft=name)
        nodes[a] = (name, xy, omega)
        clash = any(abs(g.center[2] - zt) < 1e-9 and np.hypot(*(g.center[:2] - xy)) < g.radius + r_hub + 2 * m + 1.0
                    for g in gt.gears.values() if g.radius is not None)
        if clash:
            own.add(a)
            continue
        gt.add_gear(name, (*xy, zt), omega, teeth=ch.input_teeth)
        if omega == 1:
            gt.connect(f"{a}_gear1", name)
    hubs, extra = ["input"], 0
    for cd in sorted(designs, key=lambda cd: float(np.hypot(*(nodes[cd.actuation.name][1] - ch.input)))):
        a = cd.actuation.name
        g, xy, omega = nodes[a]
        near = sorted(hubs, key=lambda n: float(np.hypot(*(gt.gears[n].center[:2] - xy))))
        last = "its shaft gear would overlap another in the train plane"
        if a not in own:
            for hub in near:
                try:
                    gt.connect(g, hub)
                    break
                except GearError as e:
                    last = e
            else:
                own.add(a)
        if a in own:  # a plane of its own, joined by shafts to this mechanism and to a hub (nearest that works)
            up = f"{g}_up" if g in gt.gears else g
            for hub in near:
                extra += 1
                z = zt - (EXTRA_PLANE + extra) * h
                hub_up = f"{hub}_up{extra}"
                try:
                    gt.add_gear(up, (*xy, z), omega, teeth=ch.input_teeth)
                    gt.add_gear(hub_up, (*gt.gears[hub].center[:2], z), 1, teeth=ch.input_teeth)
                    gt.connect(up, hub_up)
                except GearError as e:
                    last = e
                    for n in (up, hub_up):
                        gt.gears.pop(n, None)
                    continue
                gt.connect(hub, hub_up)
                if up != g:
                    gt.connect(g, up)
                elif omega == 1:
                    gt.connect(f"{a}_gear1", up)
                break
            else:
                raise DesignError(f"actuation {a!r}: its driving gear cannot be connected to the input: {last}")
            g = up
        if omega == 1:
            hubs.append(g)
    gears = gt.result()
    ren = {gd["name"]: _safe(gd["name"]) for gd in gears}
    for gd in gears:
        gd["name"] = ren[gd["name"]]
        gd["meshes_with"] = [ren[x] for x in gd["meshes_with"]]
        gd["shaft"] = ren.get(gd["shaft"], gd["shaft"])
        gd["role"] = ("input" if gd["name"] == "input" else "driving" if gd["name"].endswith("_gear1") else
                      "idler" if gd["role"] == "idler" else "shaft")
    for t in timing.values():
        t["driver_shaft"] = ren[t["driver_shaft"]]
    return gears, timing


def _aux_position(c1, dist, gt, inp, box, radius) -> np.ndarray:
    """The timing driver's axis: ``dist`` from gear 1's axis, in the direction (of 16) that keeps its
    gear (``radius``) inside the gear box and farthest from every gear already in the train."""
    others = [g.center[:2] for g in gt.gears.values()]
    best, score = None, -np.inf
    for ang in np.arange(16) * np.pi / 8:
        p = c1 + dist * np.array([np.cos(ang), np.sin(ang)])
        s = (min((float(np.hypot(*(p - o))) for o in others), default=1e9) - 1e-3 * float(np.hypot(*(p - inp)))
             - 1e3 * max(0.0, box.excess(p[None], np.array([radius]))))
        if s > score:
            best, score = p, s
    return best


def _nc_clash(aux, c1, r1, r2, other, module) -> bool:
    _, aux2, c2, s1, s2 = other
    discs = [(aux, r1), (c1, r2)]
    for ca, ra in discs:
        for cb, rb in ((aux2, s1), (c2, s2)):
            if np.hypot(*(ca - cb)) < ra + rb + 2 * module + 1.0:
                return True
    return False


def mechanism_gear_dicts(ch: Character, cd: CurveDesign) -> list:
    """design.json entries of a mechanism's own gears (gear 1, gear 2, and the idler of a positive ratio)."""
    a, m, z = cd.actuation.name, ch.module, cd.layer * ch.face_width
    ratio = mech.get(cd.type).gear_ratio
    names = [f"{a}_gear1", f"{a}_gear2"] + ([f"{a}_idler"] if len(cd.teeth) == 3 else [])
    mesh = {names[0]: [names[2] if len(names) == 3 else names[1]], names[1]: [names[2] if len(names) == 3 else names[0]]}
    if len(names) == 3:
        mesh[names[2]] = [names[0], names[1]]
    omega = {names[0]: "1", names[1]: f"{ratio:g}"}
    if len(names) == 3:
        omega[names[2]] = f"-{cd.teeth[0]}/{cd.teeth[2]}"
    out = []
    for n in names:
        c, zz = cd.gears[n]
        out.append({"name": n, "teeth": int(zz), "module": m, "center": [float(c[0]), float(c[1]), z],
                    "axis": [0.0, 0.0, 1.0], "meshes_with": mesh[n], "shaft": n, "omega": omega[n],
                    "radius": m * zz / 2, "role": "mechanism"})
    return out


def assemble(ch: Character, designs: list, train: list, timing: dict) -> tuple[Assembly, list]:
    """The whole character as one Assembly (one Driver, on the input gear) and the full gear list."""
    body = ch.part(ch.body)
    comps = [dataclasses.replace(part_component(body), fixed=True)]
    conns, markers = [], []
    gears = [dict(g) for g in train]
    by_name = {g["name"]: g for g in gears}
    for cd in designs:
        a, chain, z = cd.actuation.name, cd.chain, cd.layer * ch.face_width
        fixed = {0: cd.params[0] * cd.similarity.scale}
        mb = mechanism_builder(cd.type, a, z=z, fixed=fixed)
        asm = mb(np.concatenate([np.delete(cd.params, 0), cd.similarity.to_vector()]))
        drv = next(c for c in asm.connections if type(c) is Driver)
        conns += [c for c in asm.connections if type(c) is not Driver]
        comps += [_with_teeth(c, cd, ch.module) for c in asm.components]
        A = part_component(ch.part(chain.a))
        B = part_component(ch.part(chain.b), {cd.actuation.attach.point:
                                              np.array([*ch.part(chain.b).points[cd.actuation.attach.point], z])})
        comps += [A, B]
        conns += [Pin(PointRef(body.name, chain.body_point), PointRef(A.name, chain.a_pins[0])),
                  Pin(PointRef(A.name, chain.a_pins[1]), PointRef(B.name, chain.b_pin)),
                  Pin(asm.markers[0].point, PointRef(B.name, cd.actuation.attach.point))]
        markers.append(Marker(a, cd.actuation.marker))
        g1 = f"{a}_gear1"
        mine = mechanism_gear_dicts(ch, cd)
        if len(cd.teeth) == 3:  # the idler of a positive ratio
            c3, z3 = cd.gears[f"{a}_idler"]
            comps.append(_disc(f"{a}_idler", c3, ch.module * z3 / 2, z))
            conns += [Fixed(f"{a}_idler", free_phase=True), Phase(f"{a}_idler", g1, ratio=-cd.teeth[0] / z3)]
        if a in timing:
            t = timing[a]
            n1, n2 = f"{a}_timing_driver", f"{a}_timing_output"
            r = t["pair"].radii(0.0)
            comps += [_disc(n1, t["driver_xy"], float(r[0]), t["z"]), _disc(n2, cd.gears[g1][0], float(r[1]), t["z"])]
            conns += [Fixed(n1, free_phase=True), Fixed(n2, free_phase=True),
                      Phase(n1, t["driver_shaft"], ratio=1.0),
                      Phase(n2, "input", ratio=1.0, offset=2 * np.pi * cd.phase0, profile=cd.profile.radians),
                      Phase(g1, n2, ratio=1.0, offset=drv.offset)]
            for n, xy, other, shaft in ((n1, t["driver_xy"], n2, t["driver_shaft"]), (n2, cd.gears[g1][0], n1, g1)):
                mine.append({"name": n, "teeth": int(t["teeth"]), "module": float(t["module"]),
                             "center": [float(xy[0]), float(xy[1]), float(t["z"])], "axis": [0.0, 0.0, 1.0],
                             "meshes_with": [other], "shaft": shaft, "omega": "profile", "role": "timing",
                             "radius": float(t["pair"].radii(np.linspace(0, 1, 73))[0 if n == n1 else 1].max()),
                             "noncircular": True, "distance": t["pair"].distance})
        else:
            src = next(g["name"] for g in gears if g["role"] == "shaft" and g["shaft"] == g1)
            conns.append(Phase(g1, src, ratio=1.0, offset=drv.offset))
        for g in mine:
            if g["name"] in by_name:
                by_name[g["name"]]["meshes_with"] += g["meshes_with"]
            else:
                gears.append(g)
    # the train: every gear reached from the input, by meshes (-z_u / z_v) and shafts (1)
    conns.append(Driver("input", 1.0, 0.0))
    placed = {"input"}
    todo = ["input"]
    tg = {g["name"]: g for g in train}
    for g in train:
        if g["role"] != "driving":  # a mechanism's gear 1 is its own component already
            comps.append(_disc(g["name"], g["center"][:2], g["radius"], g["center"][2]))
            conns.append(Fixed(g["name"], free_phase=True))
    while todo:
        u = todo.pop(0)
        nxt = [(v, -tg[u]["teeth"] / tg[v]["teeth"]) for v in tg[u]["meshes_with"] if v in tg]
        nxt += [(v, 1.0) for v in tg if tg[v]["shaft"] == tg[u]["shaft"] and v != u]
        for v, ratio in nxt:
            if v not in placed:
                placed.add(v)
                todo.append(v)
                if not v.endswith("_gear1"):
                    conns.append(Phase(v, u, ratio=ratio))
    asm = Assembly(ch.name, comps, conns, markers, gravity=np.array(mech.GRAVITY))
    for g in gears:  # the gear list agrees with the components
        c = asm.component(g["name"])
        g["center"] = [float(v) for v in c.position]
    return asm, gears


def _with_teeth(c: Component, cd: CurveDesign, module: float) -> Component:
    """A mechanism gear with its pitch radius and mass from the snapped teeth."""
    n = cd.actuation.name
    key = {f"{n}_gear1": 0, f"{n}_gear2": 1}.get(c.name)
    if key is None:
        return c
    r = module * cd.teeth[key] / 2
    d = _disc(c.name, c.position[:2], r, c.position[2])
    pts = dict(c.points)
    pts["pitch"] = np.array([r, 0.0, 0.0])
    return dataclasses.replace(c, points=pts, mass=d.mass, inertia=d.inertia)


def design(ch: Character, db, progress=None, clock=time.perf_counter) -> Design:
    """Design every actuation's mechanism, connect them to the input, assemble (paper Sec. 1 steps 1-4).

    ``progress(done, total, message)`` is called after each stage."""
    from mechhw.design.solver import simulate
    from mechhw.errors import AssemblyError

    say = progress or (lambda *a: None)
    ch_chains = chains(ch)
    total = len(ch_chains) + 2
    seconds = {}
    designs = []
    for k, (chain, act) in enumerate(zip(ch_chains, ch.actuations)):
        designs.append(design_curve(ch, chain, act, db, clock=clock))
        cd = designs[-1]
        if act.timed:
            timing_profile(cd, cd.fit_phases)
        say(k + 1, total, f"{act.name}: {cd.type}, rms {cd.rms:.2f} mm")
    seconds["mechanisms"] = sum(cd.seconds for cd in designs)
    t = clock()
    place_layers(designs, ch.module)
    train, timing = connect(ch, designs)
    asm, gears = assemble(ch, designs, train, timing)
    seconds["gears"] = clock() - t
    say(total - 1, total, f"gear train: {len(gears)} gears")
    t = clock()
    try:
        simulate(asm, steps=360)
    except AssemblyError as e:
        raise DesignError(f"the assembled character does not move through its cycle: {e}") from None
    seconds["check"] = clock() - t
    say(total, total, "assembly checked over 360 phases")
    return Design(ch, designs, gears, asm, seconds)
