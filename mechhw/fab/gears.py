"""Gear outlines and solids from the print profile: involute spur gears, and non-circular pairs
whose teeth a rack cuts along the pitch curves (manifold3d booleans), checked to mesh.

``spur_shape`` asks ``mechhw.design.gears.involute`` for the exact tooth outline with the
profile's backlash and tip clearance, and gives the ``GearShape`` that ``build_parts`` turns
into a part. ``noncircular_teeth`` cuts both gears of a ``NoncircularPair`` (``rack_cut``),
measures their gap over the cycle (``mesh_clearance``) and trims gear 2 where it comes too
close (``trim_by_mate``). ``gear_solid`` takes any outline. Lengths mm, phases rev.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.design.printing import PrintProfile
from mechhw.errors import FabricationError
from mechhw.fab import solids
from mechhw.fab.parts import GearShape


def gear_solid(outline, thickness: float, profile: PrintProfile, bore_radius: float | None = None, holes=()):
    """A gear solid from its outline (k, 2) mm centred on its axis, bore (default: pin hole) and pin holes (h, 2)."""
    return solids.gear(outline, thickness, profile, bore_radius, holes)


def spur_outline(module: float, teeth: int, profile: PrintProfile, phase: float = 0.0,
                 shift: float = 0.0) -> np.ndarray:
    """Involute spur gear outline (k, 2) mm centred on (0, 0), a tooth on angle ``phase`` (rad).

    Backlash and tip clearance come from the profile; a module below ``min_module`` is a
    FabricationError.
    """
    if module < profile.min_module:
        raise FabricationError(f"module {module} mm is below the print profile's min_module {profile.min_module} mm")
    from mechhw.design.gears.involute import SpurGear

    g = SpurGear(module=module, teeth=int(teeth), shift=shift, backlash=profile.backlash,
                 tip_clearance=profile.tip_clearance)
    return g.outline(phase=phase)


def spur_shape(module: float, teeth: int, centre: str, profile: PrintProfile, phase: float = 0.0,
               shift: float = 0.0, bore_radius: float | None = None) -> GearShape:
    """A GearShape for ``build_parts``: an involute spur gear whose axis is the component's point ``centre``."""
    return GearShape(spur_outline(module, teeth, profile, phase, shift), centre, bore_radius)


# ----- non-circular pairs: teeth cut by a rack rolling on each pitch curve -------------------------
STEPS_PER_TOOTH = 12  # rack positions per tooth pitch (the swept cut between two is their hull)
CHECK_PHASES = 720  # phases of the clearance check of a non-circular pair
SAMPLE = 0.02  # mm between the points of an outline in the clearance check
TRIM_FRACTION = 0.5  # gear 2 keeps this fraction of the nominal normal gap b cos(a) from gear 1


def _tip_curve(pair, gear: int, module: float, n: int) -> np.ndarray:
    """The blank: pitch curve ``gear`` moved out by one module along its normal, (n, 2) mm, CCW."""
    L = pair.arc_length()
    p, _, nn = pair.frames(gear, np.arange(n) * (L / n))
    xy = p + module * nn
    return xy if solids.polygon_area(xy) > 0 else xy[::-1].copy()


def _largest(cs) -> np.ndarray:
    """The outer contour (k, 2) of the biggest piece of a CrossSection (the gear; cut-off crumbs go)."""
    polys = solids.section_polygons(cs)
    outer = [p for p in polys if solids.polygon_area(p) > 0]
    if not outer:
        raise FabricationError("a non-circular gear was cut away entirely by its rack")
    return max(outer, key=solids.polygon_area)


def rack_cut(pair, gear: int, teeth: int, module: float, backlash: float, tip_clearance: float,
             steps: int = STEPS_PER_TOOTH) -> np.ndarray:
    """Outline (k, 2) mm, CCW, of gear ``gear`` (1 or 2) of ``pair``: its blank (the tip curve, one
    module out) minus a basic rack that rolls on its pitch curve without slip (paper Sec. 4.3 teeth).

    The rack's pitch line lies on the tangent at the contact, its coordinate along the line equal
    to the arc length there; its teeth are ``teeth`` pitches apart (arc length / N = pi m). Each
    cutter tooth cuts while the contact is within two pitches of it (so the rack never reaches
    across a concave stretch), and the cut between two rack positions ``1/steps`` of a pitch
    apart is the hull of the two. Gear 1 keeps a tooth on the phase-0 contact, gear 2 a space.
    """
    from mechhw.design.gears.noncircular import rack_tooth

    M = solids.m3()
    L = pair.arc_length()
    P = L / teeth
    tooth = rack_tooth(module, backlash, tip_clearance, pair.pressure_angle)
    s0 = np.arange(teeth * steps + 1) * (P / steps)  # contact positions, one full turn, both ends
    p, t, nn = pair.frames(gear, s0)
    centre0 = 0.5 * P if gear == 1 else 0.0  # cutter teeth fill the spaces
    tools = []
    for k in range(teeth):
        x = centre0 + k * P
        d = (x - s0 + L / 2) % L - L / 2  # rack coordinate of the cutter tooth, from the contact
        near = np.flatnonzero(np.abs(d) <= 2 * P)
        if not len(near):
            continue
        xi = d[near, None] + tooth[None, :, 0]  # (j, k)
        placed = p[near, None] + xi[..., None] * t[near, None] + tooth[None, :, 1, None] * nn[near, None]
        ok = np.diff(near) == 1  # consecutive contact positions: their hull is the swept cut
        for j in np.flatnonzero(ok):
            tools.append(M.CrossSection.hull_points(np.ascontiguousarray(placed[j:j + 2].reshape(-1, 2))))
        if not ok.any():
            tools.append(M.CrossSection.hull_points(np.ascontiguousarray(placed[0])))
    blank = M.CrossSection([np.ascontiguousarray(_tip_curve(pair, gear, module, max(2048, 64 * teeth)))])
    return _largest(M.CrossSection.batch_boolean([blank, *tools], M.OpType.Subtract))


def _resample(poly: np.ndarray, h: float) -> np.ndarray:
    """Points (k, 2) along the closed polygon ``poly`` (n, 2), at most ``h`` mm apart (vertices kept)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    k = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / h).astype(int))
    t = np.concatenate([np.arange(j) / j for j in k])
    i = np.repeat(np.arange(len(poly)), k)
    return a[i] + t[:, None] * (b[i] - a[i])


def mesh_clearance(pair, outline1, outline2, teeth: int, phases=CHECK_PHASES, h: float = SAMPLE):
    """Smallest distance (T,) mm between the two gears of ``pair`` (outlines (k, 2) in their body
    frames) at input phases ``phases`` (T,) rev (or that many evenly spaced), near the contact.

    Two disjoint polygons are closest at a vertex of one and an edge of the other: every vertex
    of each gear within two pitches of the contact is matched (k-d tree) to the other gear's
    outline sampled ``h`` mm apart, so a figure d is at most about h^2 / (8 d) above the true
    distance. Overlapping gears give small figures, not negative ones: ``first_overlap`` tells
    them apart."""
    from scipy.spatial import cKDTree

    u = np.arange(phases) / phases if np.ndim(phases) == 0 else np.asarray(phases, float)
    L = pair.arc_length()
    win = 2.0 * L / teeth
    v1, v2 = np.asarray(outline1, float), np.asarray(outline2, float)
    f1, f2 = cKDTree(_resample(v1, h)), cKDTree(_resample(v2, h))
    n1, n2 = cKDTree(v1), cKDTree(v2)
    u_tab, s_tab = pair.arc_table()
    s = np.interp(u - np.floor(u), u_tab, s_tab)
    c1, _, _ = pair.frames(1, s)
    c2, _, _ = pair.frames(2, s)
    ang, off = pair.relative_pose(u)
    out = np.full(len(u), np.inf)
    for near, verts, tree, sign in ((n1.query_ball_point(c1, win), v1, f2, 1), (n2.query_ball_point(c2, win), v2, f1, -1)):
        j = np.repeat(np.arange(len(u)), [len(k) for k in near])  # phase of each (phase, vertex) row
        if not len(j):
            continue
        x = verts[np.concatenate(near).astype(int)]
        c, si = np.cos(ang[j]), np.sin(ang[j])
        if sign > 0:  # gear 1's vertices near the contact, into gear 2's frame: R q + off
            y = np.stack([c * x[:, 0] - si * x[:, 1], si * x[:, 0] + c * x[:, 1]], -1) + off[j]
        else:  # gear 2's into gear 1's: R^T (q - off)
            z = x - off[j]
            y = np.stack([c * z[:, 0] + si * z[:, 1], -si * z[:, 0] + c * z[:, 1]], -1)
        np.minimum.at(out, j, tree.query(y)[0])
    return out


def first_overlap(pair, outline1, outline2, u: float = 0.0) -> float:
    """Area (mm^2) the two gears share at input phase ``u`` rev (exact polygon boolean)."""
    M = solids.m3()
    ang, off = pair.relative_pose(np.array([u]))
    R = np.array([[np.cos(ang[0]), -np.sin(ang[0])], [np.sin(ang[0]), np.cos(ang[0])]])
    a = M.CrossSection([np.ascontiguousarray(np.asarray(outline1, float) @ R.T + off[0])])
    b = M.CrossSection([np.ascontiguousarray(np.asarray(outline2, float))])
    return float((a ^ b).area())


def trim_by_mate(pair, outline2, outline1, teeth: int, gap: float, phases) -> np.ndarray:
    """Gear 2's outline (k, 2) minus gear 1's, grown by ``gap`` mm, placed at each input phase of
    ``phases`` (T,) rev: what is left keeps ``gap`` from gear 1 there. Only gear 1's part within
    three pitches of the contact is placed."""
    M = solids.m3()
    L = pair.arc_length()
    g1 = M.CrossSection([np.ascontiguousarray(outline1)]).offset(gap, M.JoinType.Round, 2.0, 64)
    u = np.asarray(phases, float)
    u_tab, s_tab = pair.arc_table()
    c1, _, _ = pair.frames(1, np.interp(u - np.floor(u), u_tab, s_tab))
    ang, off = pair.relative_pose(u)
    tools = []
    for j in range(len(u)):
        disc = M.CrossSection([np.ascontiguousarray(solids.circle(c1[j], 3.0 * L / teeth, 64))])
        R = np.array([[np.cos(ang[j]), -np.sin(ang[j])], [np.sin(ang[j]), np.cos(ang[j])]])
        for poly in solids.section_polygons(g1 ^ disc):
            tools.append(M.CrossSection([np.ascontiguousarray(poly @ R.T + off[j])]))
    g2 = M.CrossSection([np.ascontiguousarray(outline2)])
    return _largest(M.CrossSection.batch_boolean([g2, *tools], M.OpType.Subtract))


@dataclasses.dataclass(frozen=True)
class NoncircularTeeth:
    """Printable outlines of a non-circular pair and what its clearance check measured (mm, rev)."""

    outline1: np.ndarray  # (k, 2) gear 1 in its body frame about its axis, CCW
    outline2: np.ndarray  # (k, 2) gear 2 likewise
    teeth: int
    module: float
    min_clearance: float  # smallest gap over the checked phases
    max_clearance: float  # largest of the per-phase smallest gaps (the teeth stay this close)
    trimmed_phases: int  # phases at which gear 2 had to be trimmed by gear 1's motion
    checked_phases: int


def noncircular_teeth(pair, teeth: int, module: float, profile: PrintProfile, steps: int = STEPS_PER_TOOTH,
                      phases: int = CHECK_PHASES) -> NoncircularTeeth:
    """Printable toothed outlines of both gears of a non-circular ``pair`` (each in its body frame
    about its own axis at phase 0, ``NoncircularPair``'s frames), checked to mesh.

    Each gear is cut by its rack (``rack_cut``) with the profile's backlash and tip clearance, as
    a spur gear of the build is. The pair is then checked at ``phases`` input phases: wherever
    gear 2 comes closer to gear 1 than ``TRIM_FRACTION`` of the nominal normal gap
    (backlash cos(a)), gear 2 is trimmed by gear 1 placed at those phases and their neighbours.
    FabricationError if the gears still overlap or come closer than a quarter of that gap."""
    if module < profile.min_module:
        raise FabricationError(f"module {module:.4g} mm is below the print profile's min_module {profile.min_module} mm")
    b, c = profile.backlash, profile.tip_clearance
    o1 = rack_cut(pair, 1, teeth, module, b, c, steps)
    o2 = rack_cut(pair, 2, teeth, module, b, c, steps)
    nominal = b * np.cos(pair.pressure_angle)
    u = np.arange(phases) / phases
    gap = mesh_clearance(pair, o1, o2, teeth, u)
    low = np.flatnonzero(gap < TRIM_FRACTION * nominal)
    if len(low):
        near = np.unique((low[:, None] + np.arange(-2, 3)[None]) % phases)
        o2 = trim_by_mate(pair, o2, o1, teeth, TRIM_FRACTION * nominal + SAMPLE, u[near])
        gap = mesh_clearance(pair, o1, o2, teeth, u)
    overlap = first_overlap(pair, o1, o2)
    if overlap > 1e-9 or gap.min() < 0.25 * nominal:
        k = int(np.argmin(gap))
        raise FabricationError(f"non-circular pair of {teeth} teeth, module {module:.4g} mm: the gears come "
                               f"{gap[k]:.3f} mm close at input phase {u[k]:.4f} rev (overlap {overlap:.3g} mm^2 "
                               f"at phase 0), under a quarter of the backlash gap {nominal:.3f} mm")
    return NoncircularTeeth(o1, o2, int(teeth), float(module), float(gap.min()), float(gap.max()), len(low), phases)
