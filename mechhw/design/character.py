"""The articulated character (paper Sec. 1 steps 1-4): parts, pins, actuation curves, and its design.

A character is drawn in the world xy plane (mm) at its drawn pose: rigid parts with an
outline polygon (n, 2), a thickness and a mass, named points, pins joining parts, one fixed
body part. Each actuation names a point on a part (the marker, where its curve was drawn)
and the point where a driving mechanism is pinned to that part (``attach``, default the
marker); its target curve is (m, 2) mm with optional phases (m,) rev (timing).

Every actuated part ``B`` hangs from the body through one other part ``A``: body -H- A -K- B
(a dyad). Pinning a mechanism's attachment point to B removes the dyad's two degrees of
freedom, so the whole character moves with the one input. The marker's target is carried to
the attachment point by the dyad's closed-form inverse kinematics (branch of the drawn pose),
which gives the curve the motion database is queried with (Fig. 5 right).

:func:`design_curve` queries the database, keeps mechanisms whose gears lie in the gear box
(position and size; default :func:`default_gearbox`) and whose crank pins print
(``design.printable``: bounds from the character's print profile, held through every fit),
ranks them by fit plus compactness, fits
the placed mechanism to the attachment curve, re-fits it with the marker on the character part,
snaps its gears to integer teeth and re-fits; a timed curve is fitted untimed and keeps the phase
at which each target point is passed (for ``drivetrain.timing_profile``). Lengths mm, rad, rev.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from mechhw.design import mechanisms as mech
from mechhw.design.assembly import Assembly, Component, Marker, Pin, PointRef
from mechhw.design.placement import Similarity, place_assembly
from mechhw.design.fit import curve_distance
from mechhw.design.gear_snap import MIN_TEETH, min_distance, snap_options  # noqa: F401  (snap_options: API)
from mechhw.design.printable import crank_lower_bounds, crank_problem, printable_start as _printable_start
from mechhw.design.synthesis import Infeasible, optimize
from mechhw.errors import AssemblyError, DesignError, InputError  # noqa: F401  (DesignError: part of this API)

PLA_DENSITY = mech.PLA_DENSITY  # kg/mm^3
GEARBOX_WIDTH = 3.0  # default gear box: this many curve spans wide ...
GEARBOX_HEIGHT = 2.0  # ... this many tall ...
GEARBOX_GAP = 0.25  # ... its top this many spans below the curve's lowest point
COMPACT_WEIGHT = 0.02  # ranking: rms (mm) + this x mechanism extent (mm): 50 mm larger ~ 1 mm worse
_RANK_T = np.arange(180) / 180  # rev: phases of a lifted match's re-measured curve
SCALE_RANGE = (0.2, 5.0)  # placement scale of a database mechanism (it is drawn 20-80 mm across)


# ----- the user model ------------------------------------------------------------------------------------
@dataclasses.dataclass
class Part:
    """A rigid body part: outline (n, 2) mm CCW or CW, points name -> (2,) mm, thickness mm, mass kg."""

    name: str
    outline: np.ndarray
    points: dict
    thickness: float = 3.0
    mass: float | None = None  # default: PLA of the outline's area times the thickness
    mesh: str | None = None  # the mesh file the outline came from, if any

    def mass_properties(self) -> tuple[float, np.ndarray, float]:
        """(mass kg, centroid (2,) mm, Izz about the centroid kg mm^2) of the extruded outline."""
        x, y = self.outline[:, 0], self.outline[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        cr = x * yn - xn * y
        a = 0.5 * cr.sum()
        if abs(a) < 1e-12:
            c = self.outline.mean(0)
            return float(self.mass or 0.0), c, 0.0
        cx = ((x + xn) * cr).sum() / (6 * a)
        cy = ((y + yn) * cr).sum() / (6 * a)
        jo = ((x * x + x * xn + xn * xn + y * y + y * yn + yn * yn) * cr).sum() / 12.0  # polar, about origin
        mass = self.mass if self.mass is not None else PLA_DENSITY * abs(a) * self.thickness
        izz = mass / a * jo - mass * (cx * cx + cy * cy)
        return float(mass), np.array([cx, cy]), float(abs(izz))


@dataclasses.dataclass
class Actuation:
    """A point on a part and the closed curve (m, 2) mm it should follow (phases (m,) rev if timed)."""

    name: str
    marker: PointRef
    attach: PointRef
    curve: np.ndarray
    phases: np.ndarray | None = None
    types: tuple | None = None  # mechanism types to choose from (default: the database's)
    gearbox: "GearBox | None" = None  # this curve's own gear box (default: the character's)

    @property
    def timed(self) -> bool:
        return self.phases is not None


@dataclasses.dataclass
class GearBox:
    """Axis-aligned region (mm) every mechanism's gears and ground pivots must lie in."""

    center: np.ndarray  # (2,)
    size: np.ndarray  # (2,) width, height

    @property
    def lo(self) -> np.ndarray:  # (2,) lower-left corner
        return self.center - self.size / 2

    @property
    def hi(self) -> np.ndarray:  # (2,) upper-right corner
        return self.center + self.size / 2

    def excess(self, centres: np.ndarray, radii: np.ndarray) -> float:
        """How far (mm) the worst of the discs (k, 2), (k,) leaves the box (<= 0: all inside)."""
        out = np.maximum(self.lo - (centres - radii[:, None]), (centres + radii[:, None]) - self.hi)
        return float(out.max())


@dataclasses.dataclass
class Character:
    """An articulated character to animate. ``source`` (the file) and ``fields`` (object -> file
    field) let errors name where a problem was written."""

    name: str
    parts: list
    pins: list  # Pin between part points
    body: str
    actuations: list
    input: np.ndarray  # (2,) mm, the input driver's axis
    gearbox: GearBox | None = None
    module: float = 1.5
    input_teeth: int = 20
    face_width: float = 5.0  # mm between gear planes
    print_profile: object = None
    time_limit: float = 6.0  # s of optimization per curve
    source: str = "<character>"

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(name)


@dataclasses.dataclass
class Chain:
    """body -H- A -K- B: world points (2,) mm of the drawn pose and the two parts' names."""

    a: str
    b: str
    H: np.ndarray
    K: np.ndarray
    body_point: str  # name of H on the body
    a_pins: tuple  # (point of A at H, point of A at K)
    b_pin: str  # point of B at K


def default_gearbox(curve: np.ndarray) -> GearBox:
    """The gear box used when a character gives none: GEARBOX_WIDTH x GEARBOX_HEIGHT curve spans,
    centred under the curve with its top GEARBOX_GAP spans below the curve's lowest point."""
    c = np.asarray(curve, float)
    span = float(np.max(np.ptp(c, axis=0)))
    cx = 0.5 * (c[:, 0].min() + c[:, 0].max())
    top = c[:, 1].min() - GEARBOX_GAP * span
    return GearBox(np.array([cx, top - GEARBOX_HEIGHT * span / 2]), np.array([GEARBOX_WIDTH, GEARBOX_HEIGHT]) * span)


# ----- validation and the dyads ---------------------------------------------------------------------------
def _fail(ch: Character, field: str, msg: str):
    raise InputError(ch.source, field, msg)


def chains(ch: Character) -> list[Chain]:
    """The dyad of every actuation (InputError naming the part or point that breaks the rules)."""
    names = [p.name for p in ch.parts]
    if ch.body not in names:
        _fail(ch, "body", f"no part named {ch.body!r} (parts: {', '.join(names)})")
    for k, pin in enumerate(ch.pins):
        for side, ref in (("a", pin.a), ("b", pin.b)):
            _point(ch, ref, f"pins[{k}].{side}")
        pa, pb = _point(ch, pin.a, ""), _point(ch, pin.b, "")
        if np.hypot(*(pa - pb)) > 1e-6 * max(1.0, np.abs(pa).max()):
            _fail(ch, f"pins[{k}]", f"{pin.a} at {pa.round(3).tolist()} and {pin.b} at {pb.round(3).tolist()} "
                                     "must be the same point in the drawn pose")
    of = {n: [] for n in names}
    for k, pin in enumerate(ch.pins):
        if pin.a.component == pin.b.component:
            _fail(ch, f"pins[{k}]", f"joins part {pin.a.component!r} to itself")
        of[pin.a.component].append((pin.a.point, pin.b))
        of[pin.b.component].append((pin.b.point, pin.a))
    out, used = [], {ch.body}
    for k, act in enumerate(ch.actuations):
        w = f"actuations[{k}]"
        _point(ch, act.marker, f"{w}.point")
        _point(ch, act.attach, f"{w}.attach")
        b = act.attach.component
        if act.marker.component != b:
            _fail(ch, f"{w}.point", f"must be on the part the mechanism is pinned to ({b!r}), got {act.marker}")
        if b == ch.body:
            _fail(ch, f"{w}.attach", f"is on the fixed body {b!r}: it cannot move")
        if b in used:
            _fail(ch, f"{w}.attach", f"part {b!r} is already moved by another actuation")
        pins_b = of[b]
        if len(pins_b) != 1 or pins_b[0][1].component == ch.body:
            _fail(ch, f"{w}.attach", f"part {b!r} must hang from the body through one other part "
                                     f"(body - A - {b}); it has {len(pins_b)} pin(s)"
                                     + (" to the body itself (1 degree of freedom)" if pins_b and
                                        pins_b[0][1].component == ch.body else ""))
        kb, ka = pins_b[0]
        a = ka.component
        to_body = [(pa, o) for pa, o in of[a] if o.component == ch.body]
        if a in used or len(of[a]) != 2 or len(to_body) != 1:
            _fail(ch, f"{w}.attach", f"part {a!r} (between the body and {b!r}) must have exactly two pins, one to "
                                     f"the body {ch.body!r} and one to {b!r}")
        used |= {a, b}
        out.append(Chain(a, b, _point(ch, to_body[0][1], ""), _point(ch, ka, ""), to_body[0][1].point,
                         (to_body[0][0], ka.point), kb))
    free = [n for n in names if n not in used]
    if free:
        _fail(ch, "parts", f"part {free[0]!r} is moved by no actuation (it would swing freely)")
    if not ch.actuations:
        _fail(ch, "actuations", "give at least one actuation (a point and its curve)")
    return out


def _point(ch: Character, ref: PointRef, field: str) -> np.ndarray:
    try:
        part = ch.part(ref.component)
    except KeyError:
        _fail(ch, field, f"no part named {ref.component!r} (parts: {', '.join(p.name for p in ch.parts)})")
    if ref.point not in part.points:
        _fail(ch, field, f"part {ref.component!r} has no point {ref.point!r} (points: {', '.join(part.points)})")
    return np.asarray(part.points[ref.point], float)


def attach_curve(ch: Character, k: int, chain: Chain | None = None) -> np.ndarray:
    """The curve (m, 2) mm actuation k's attachment point must follow for its marker to follow its
    target (InputError naming the file, the actuation's curve and the point out of reach)."""
    act = ch.actuations[k]
    chain = chain or chains(ch)[k]
    part = ch.part(chain.b)
    try:
        return dyad_ik(chain.H, chain.K, part.points[act.marker.point], part.points[act.attach.point], act.curve)
    except InputError as e:
        raise InputError(ch.source, f"actuations[{k}].curve", f"actuation {act.name!r}: {e.field} {e.message}") from None


def dyad_ik(H, K, X0, Q0, target, what: str = "curve") -> np.ndarray:
    """Attachment positions (m, 2) mm that put the marker (drawn at X0 on B) at ``target`` (m, 2),
    for the dyad H (fixed) -> K (A-B pin) with B carrying X0 and Q0; InputError (``what``, the point) if
    a target point is out of reach."""
    H, K, X0, Q0 = (np.asarray(v, float) for v in (H, K, X0, Q0))
    x = np.asarray(target, float)
    l1, l2 = np.hypot(*(K - H)), np.hypot(*(X0 - K))
    d = np.hypot(*(x - H).T)
    bad = (d > l1 + l2) | (d < abs(l1 - l2))
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise InputError(what, f"point {j + 1}", f"({x[j, 0]:.1f}, {x[j, 1]:.1f}) is {d[j]:.1f} mm from the pivot at "
                                                 f"({H[0]:.1f}, {H[1]:.1f}); the parts reach only {abs(l1 - l2):.1f} "
                                                 f"to {l1 + l2:.1f} mm")
    s = 1.0 if (K - H)[0] * (X0 - H)[1] - (K - H)[1] * (X0 - H)[0] >= 0 else -1.0  # the drawn knee side
    e = (x - H) / d[:, None]
    along = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)
    h = np.sqrt(np.maximum(l1 ** 2 - along ** 2, 0.0))
    # K keeps the side of the line H -> X it has in the drawn pose: cross(K - H, X - H) has sign s
    Kt = H + along[:, None] * e - s * h[:, None] * np.stack([-e[:, 1], e[:, 0]], 1)
    ang = np.arctan2(*(x - Kt).T[::-1]) - np.arctan2(*(X0 - K)[::-1])
    c, sn = np.cos(ang), np.sin(ang)
    q = Q0 - K
    return Kt + np.stack([c * q[0] - sn * q[1], sn * q[0] + c * q[1]], 1)


# ----- builders: a placed mechanism, alone or pinned to its dyad -------------------------------------------
def _split(theta, P):
    return theta[:P], Similarity.from_vector(theta[P:P + 4], 2)


def _lift(v, z=0.0) -> np.ndarray:
    return np.array([v[0], v[1], z], float)


def mechanism_builder(type_name: str, prefix: str, z: float = 0.0, fixed: dict | None = None) -> Callable:
    """theta -> the placed Assembly of a database type, components named ``prefix_<name>`` at height z.

    theta = [free parameters, log scale, angle, tx, ty]; ``fixed`` maps a parameter index to a world
    length (mm) it keeps: the parameter is that length over the placement scale (snapped gears)."""
    mt = mech.get(type_name)
    fixed = dict(fixed or {})
    free = [i for i in range(mt.nparams) if i not in fixed]

    def full(theta):
        theta = np.asarray(theta, float)
        s = float(np.exp(theta[len(free)]))
        p = np.empty(mt.nparams)
        p[free] = theta[:len(free)]
        for i, w in fixed.items():
            p[i] = w / s
        return p, Similarity.from_vector(theta[len(free):len(free) + 4], 2)

    def build(theta):
        p, sim = full(theta)
        asm = place_assembly(mt.build_fn(p), sim)
        return _rename(asm, prefix, z)

    build.full = full
    build.free = free
    return build


def _rename(asm: Assembly, prefix: str, z: float) -> Assembly:
    from mechhw.design.kinds import kind_of

    def comp(n):
        return f"{prefix}_{n}"

    def point(r):
        return PointRef(comp(r.component), r.point)

    comps = [dataclasses.replace(c, name=comp(c.name), position=c.position + np.array([0, 0, z])) for c in asm.components]
    conns = [kind_of(c).rename(c, point, comp) for c in asm.connections]
    marks = [Marker(m.name, point(m.point)) for m in asm.markers]
    return Assembly(asm.name, comps, conns, marks, gravity=asm.gravity)


def part_component(part: Part, extra: dict | None = None) -> Component:
    """The Component of a character part: its points (z = 0 unless ``extra`` gives others) and mass."""
    mass, com, izz = part.mass_properties()
    pts = {k: _lift(v) for k, v in part.points.items()}
    pts.update(extra or {})
    side = izz / 2 + mass * part.thickness ** 2 / 12  # in-plane axes: a plate's, split evenly (planar motion uses izz)
    return Component(part.name, points=pts, mass=mass, com=_lift(com), inertia=np.array([side, side, izz]))


def chain_builder(ch: Character, chain: Chain, act: Actuation, mbuild: Callable, z: float = 0.0) -> Callable:
    """theta -> the placed mechanism pinned to its dyad, with the actuation's marker on part B."""
    body = Component(f"{act.name}_body", points={chain.body_point: _lift(chain.H)}, fixed=True)
    A = part_component(ch.part(chain.a))
    B = part_component(ch.part(chain.b), {act.attach.point: _lift(ch.part(chain.b).points[act.attach.point], z)})
    prefix = act.name

    def build(theta):
        m = mbuild(theta)
        mk = m.markers[0].point
        conns = list(m.connections) + [
            Pin(PointRef(body.name, chain.body_point), PointRef(A.name, chain.a_pins[0])),
            Pin(PointRef(A.name, chain.a_pins[1]), PointRef(B.name, chain.b_pin)),
            Pin(mk, PointRef(B.name, act.attach.point))]
        return Assembly(f"{prefix}_chain", m.components + [body, A, B], conns,
                        [Marker(act.name, act.marker)], gravity=m.gravity)

    return build


def gear_discs(type_name: str, p, sim: Similarity, module: float) -> tuple[np.ndarray, np.ndarray]:
    """World centres (k, 2) and tip radii (k,) mm of a placed geared type's gears (and its idler room)."""
    mt = mech.get(type_name)
    d, phi = p[0], p[1]
    O2 = d * np.array([np.cos(phi), np.sin(phi)])
    r1, r2 = mech.pitch_radii(mt.gear_ratio, d)
    cs, rs = [np.zeros(2), O2], [r1, r2]
    if mt.gear_ratio > 0:
        cs.append(O2 * (r1 + d / 6) / d)
        rs.append(d / 6)
    return sim.apply(np.array(cs)), sim.scale * np.array(rs) + module


# ----- per-curve design -------------------------------------------------------------------------------------
@dataclasses.dataclass
class CurveDesign:
    """One actuation's mechanism: its type, parameters (full, mechanism frame), placement, gears and errors."""

    actuation: Actuation
    chain: Chain
    type: str
    params: np.ndarray
    similarity: Similarity
    teeth: tuple  # (z1, z2) or (z1, z2, z_idler)
    gears: dict  # name -> (centre (2,), teeth)
    layer: int
    rms: float  # mm, marker to target (point-to-curve), after the snap
    max_error: float
    rms_before_snap: float
    seconds: float
    candidates: int  # database matches with their gears in the box
    extent: np.ndarray  # (4,) placed mechanism bounding box over the cycle
    gearbox: GearBox
    profile: object = None  # PhaseProfile of the timing pair (timed curves)
    phase0: float = 0.0  # mechanism phase (rev) at input phase 0, timed curves
    fit_phases: np.ndarray | None = None  # (m,) mechanism phase of each target point (timed curves)


def _feasible(type_name, box, module, full, profile=None, keep_off=None):
    """theta -> None or why not; ``keep_off`` (xy (2,), mm): gear 1's axis stays that far from xy
    (the input's axis: two train gears between them would otherwise overlap)."""
    mt = mech.get(type_name)

    def check(theta):
        p, sim = full(theta)
        if not SCALE_RANGE[0] <= sim.scale <= SCALE_RANGE[1]:
            return f"placement scale {sim.scale:.3g} outside {SCALE_RANGE}"
        if r := (mt.check(p) or crank_problem(type_name, p, sim.scale, module, profile)):
            return r
        need = min_distance(type_name, module)
        if sim.scale * p[0] < need:
            return f"gear shafts {sim.scale * p[0]:.1f} mm apart, under the {need:.1f} mm that {MIN_TEETH}-tooth gears need"
        if keep_off is not None and np.hypot(*(sim.apply(np.zeros(2)) - keep_off[0])) < keep_off[1]:
            return f"gear 1's axis within {keep_off[1]:.1f} mm of the input's: no room for the train gears between"
        ex = box.excess(*gear_discs(type_name, p, sim, module))
        return f"a gear leaves the gear box by {ex:.1f} mm" if ex > 0 else None

    return check


def _extents(type_name: str, P, sims) -> np.ndarray:
    from mechhw.design.database import swept_points

    mt = mech.get(type_name)
    pts = swept_points([mt.build_fn(p) for p in P])
    out = np.full((len(P), 4), np.nan)
    for i, (q, sim) in enumerate(zip(pts, sims)):
        w = sim.apply(q)
        if np.isfinite(w).all():
            out[i] = np.concatenate([w.min(0), w.max(0)])
    return out


def _opt(build, theta, target, feasible, marker, iters, limit, phases=None, lo=None):
    lo = np.full(len(theta), -np.inf) if lo is None else lo
    theta = np.maximum(theta, lo)  # a start under a crank bound is lifted onto it
    hi = np.full(len(theta), np.inf)
    return optimize(build, theta, lo, hi, target, marker=marker, timing=phases is not None, phases=phases,
                    feasible=feasible,
                    transform=False, maxiter=iters, outer=2, time_limit=limit, method="trf")


def design_curve(ch: Character, chain: Chain, act: Actuation, db, layer: int = 0, pool: int = 60,
                 refine: int = 2, clock=time.perf_counter) -> CurveDesign:
    """Query, place in the gear box, optimize on the attachment curve, re-optimize on the character,
    snap the gears to teeth: one actuation's mechanism (DesignError naming the curve if none fits)."""
    from mechhw.design import database

    t0 = clock()
    Q = attach_curve(ch, ch.actuations.index(act), chain)
    box = act.gearbox or ch.gearbox or default_gearbox(Q)
    types = list(act.types) if act.types else None
    arc = arc_phases(act.curve, act.phases) if act.timed else None
    matches = database.query(db, Q, k=pool, anchor=box.center, types=types, per_type=max(4, pool // 8),
                             both_directions=not act.timed)
    ok, worst, small, prof = [], np.inf, 0, ch.print_profile
    off = (np.asarray(ch.input, float), ch.module * (ch.input_teeth + 2) + 1.0)  # two input-size gears' tips + 1 mm
    for m in matches:  # cranks too short to print are lengthened; the fits recover the curve
        q = _printable_start(m.type, m.params, m.similarity.scale, ch.module, prof)
        if not np.array_equal(q, m.params):  # rank it by the curve it now traces
            m.params, d = q, curve_distance(Q, m.similarity.apply(mech.get(m.type).trace(q, _RANK_T)[:, :2]))
            m.rms = float(np.sqrt(np.mean(d ** 2)))
        c, rad = gear_discs(m.type, m.params, m.similarity, ch.module)
        ex = box.excess(c, rad)
        tiny = not (SCALE_RANGE[0] <= m.similarity.scale <= SCALE_RANGE[1]
                    and m.similarity.scale * m.params[0] >= min_distance(m.type, ch.module)
                    and not crank_problem(m.type, m.params, m.similarity.scale, ch.module, prof))
        small += bool(tiny and ex <= 0)
        worst = min(worst, ex) if not tiny else worst
        if ex <= 0 and not tiny:
            ok.append(m)
    if not ok:
        why = (f"{small} are too small for gears of {MIN_TEETH} teeth on module {ch.module:g} mm or crank pins, "
               if small else "") + (f"the best of the others leaves the box by {worst:.1f} mm"
                                    if np.isfinite(worst) else "no other is left")
        raise DesignError(f"actuation {act.name!r}: none of the {len(matches)} closest database mechanisms fits the "
                          f"gear box {_box_text(box)} ({why}): make the gear box larger, move it nearer the "
                          "curve, or draw the curve larger")
    by_type: dict = {}
    for m in ok:
        by_type.setdefault(m.type, []).append(m)
    for t, ms in by_type.items():
        for m, e in zip(ms, _extents(t, [m.params for m in ms], [m.similarity for m in ms])):
            m.extent = e
    ok = [m for m in ok if m.extent is not None and np.isfinite(m.extent).all()]
    ok.sort(key=lambda m: m.rms + COMPACT_WEIGHT * float(np.max(m.extent[2:] - m.extent[:2])))
    best, best_score = None, np.inf
    budget = ch.time_limit
    for m in ok[:refine]:
        build = mechanism_builder(m.type, act.name)
        th0 = np.concatenate([m.params, m.similarity.to_vector()])
        feas = _feasible(m.type, box, ch.module, build.full, prof, off)
        if feas(th0):
            continue
        try:
            lo = crank_lower_bounds(mech.get(m.type).param_names, build.free, th0, prof)
            r = _opt(build, th0, Q, feas, "P", 12, 0.25 * budget / refine, arc, lo)
        except (AssemblyError, Infeasible):
            continue
        p, sim = build.full(r.params)
        ext = _extents(m.type, [p], [sim])[0]
        score = r.rms + COMPACT_WEIGHT * float(np.max(ext[2:] - ext[:2])) if np.isfinite(ext).all() else np.inf
        if score < best_score:
            best, best_score = (m.type, r.params), score
    if best is None:
        raise DesignError(f"actuation {act.name!r}: no mechanism could be fitted to its curve with its gears in the "
                          f"gear box {_box_text(box)}")
    type_name, th = best
    mbuild = mechanism_builder(type_name, act.name, z=layer * ch.face_width)
    cbuild = chain_builder(ch, chain, act, mbuild, z=layer * ch.face_width)
    feas = _feasible(type_name, box, ch.module, mbuild.full, prof, off)
    left = max(0.5, budget - (clock() - t0))
    try:
        r2 = _opt(cbuild, th, act.curve, feas, act.name, 12, 0.5 * left, arc,
                  crank_lower_bounds(mech.get(type_name).param_names, mbuild.free, th, prof))
    except (AssemblyError, Infeasible) as e:
        raise DesignError(f"actuation {act.name!r}: {type_name} pinned to part {chain.b!r}: {e}") from None
    # snap the gears to integer teeth on the module; the world shaft distance is then fixed
    p, sim = mbuild.full(r2.params)
    mt = mech.get(type_name)
    for teeth, dist in snap_options(mt.gear_ratio, sim.scale * p[0],
                                    sim.scale * mech.pitch_radii(mt.gear_ratio, p[0])[0], ch.module):
        fbuild = mechanism_builder(type_name, act.name, z=layer * ch.face_width, fixed={0: dist})
        th_f = np.concatenate([np.delete(p, 0), sim.to_vector()])
        ffeas = _feasible(type_name, box, ch.module, fbuild.full, prof, off)
        why = ffeas(th_f)
        if not why:
            break
    else:
        raise DesignError(f"actuation {act.name!r}: with its gears snapped to {teeth} teeth the mechanism "
                          f"{type_name} fails: {why}")
    fcb = chain_builder(ch, chain, act, fbuild, z=layer * ch.face_width)
    left = max(0.5, budget - (clock() - t0))
    try:
        r3 = _opt(fcb, th_f, act.curve, ffeas, act.name, 10, left, arc,
                  crank_lower_bounds(mt.param_names, fbuild.free, th_f, prof))
    except (AssemblyError, Infeasible) as e:
        raise DesignError(f"actuation {act.name!r}: {type_name} with {teeth} teeth: {e}") from None
    p, sim = fbuild.full(r3.params)
    ext = _extents(type_name, [p], [sim])[0]
    cd = CurveDesign(act, chain, type_name, p, sim, teeth, {}, layer, r3.rms, r3.max_error, r2.rms,
                     clock() - t0, len(ok), ext, box)
    cd.gears = mechanism_gears(cd, ch.module)
    if act.timed:  # the phase at which the mechanism passes each target point, for the timing pair
        from mechhw.design.fit import closest_correspondence

        cd.fit_phases = _passing_phases(closest_correspondence(r3.curve, act.curve), r3.phases, act.phases)
    return cd


def arc_phases(curve, phases) -> np.ndarray:
    """Phases (m,) rev spreading the points of a timed curve (m, 2) uniformly by arc length, in the
    order of their timing ``phases`` (m,): the untimed mechanism is fitted at these."""
    order = np.argsort(np.mod(phases, 1.0), kind="stable")
    c = np.asarray(curve, float)[order]
    seg = np.hypot(*(np.roll(c, -1, axis=0) - c).T)
    out = np.empty(len(c))
    out[order] = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
    return out


def _passing_phases(closest, fitted, wanted) -> np.ndarray:
    """Each target point's closest phase on the traced curve where those run forward in the wanted
    timing order, else the phases the fit paired them with."""
    o = np.argsort(np.mod(wanted, 1.0), kind="stable")
    step = np.mod(np.diff(np.asarray(closest, float)[o]) + 0.5, 1.0) - 0.5
    return np.asarray(closest if np.all(step > 0) else fitted, float)


def _box_text(box: GearBox) -> str:
    return f"{box.size[0]:.0f} x {box.size[1]:.0f} mm at ({box.center[0]:.0f}, {box.center[1]:.0f})"


def mechanism_gears(cd: CurveDesign, module: float) -> dict:
    """name -> (world centre (2,), teeth) of a designed mechanism's gears (idler included)."""
    from mechhw.design.gears.involute import idler_position

    d, phi = cd.params[0], cd.params[1]
    c1 = cd.similarity.apply(np.zeros(2))
    c2 = cd.similarity.apply(d * np.array([np.cos(phi), np.sin(phi)]))
    n = cd.actuation.name
    out = {f"{n}_gear1": (c1, cd.teeth[0]), f"{n}_gear2": (c2, cd.teeth[1])}
    if len(cd.teeth) == 3:
        r1, r2, r3 = (module * z / 2 for z in cd.teeth)
        out[f"{n}_idler"] = (idler_position(c1, r1, c2, r2, r3, side=1), cd.teeth[2])
    return out
