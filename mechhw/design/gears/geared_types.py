"""Real gears for the geared mechanism types (geared five-bar, geared slider; paper Fig. 4).

``mechanisms`` draws a geared type's two gears as pitch circles whose radii realise its
ratio r = omega2 / omega1 kinematically (a Phase connection). Here they become printable
spur gears: integer teeth z1, z2 on one module m with z1 / z2 = |r| exactly
(``involute.teeth_for_ratio``). A negative ratio is one external pair at the shaft distance
d = m (z1 + z2) / 2, so d must be a multiple of m (p + q) / 2 for the reduced ratio p / q:
``snap_distance`` moves it there. A positive ratio keeps d and adds an idler of z3 teeth
(``involute.idler_teeth``) whose pitch circle touches both (``involute.idler_position``,
left of O1 -> O2), joined by Phase connections idler = -z1 / z3 gear1 (so gear2 = r gear1
through it). Lengths mm (mechanism units: a placement scale s turns module m / s into m).
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np

from mechhw.design import mechanisms as mech
from mechhw.design.assembly import Component, Fixed, Phase
from mechhw.design.gears.involute import idler_position, idler_teeth, teeth_for_ratio
from mechhw.design.mechanism_library import GEAR_THICKNESS, PLA_DENSITY
from mechhw.errors import GearError

MIN_TEETH = 17  # no undercut at 20 degrees without a profile shift
CLEARANCE = 1.0  # mm between the tip circles of gears that do not mesh


@dataclasses.dataclass
class GearedAssembly:
    """A geared type's Assembly with real gears; ``gears``: name -> (centre (2,) mm, teeth)."""

    assembly: object
    module: float
    gears: dict
    meshes: list  # (name, name) pairs in contact

    def pitch_radius(self, name: str) -> float:
        return self.module * self.gears[name][1] / 2


def _reduced(ratio: float) -> Fraction:
    """z2 / z1 as a fraction for omega2 / omega1 = ratio (z1 omega1 = -z2 omega2 up to sign)."""
    return Fraction(1, 1) / Fraction(abs(ratio)).limit_denominator(1000)


def _disc(name: str, centre, radius: float, keep: Component | None = None) -> Component:
    pts = dict(keep.points) if keep is not None else {"O": np.zeros(3)}
    pts["pitch"] = np.array([radius, 0.0, 0.0])
    mass = float(PLA_DENSITY * GEAR_THICKNESS * np.pi * radius ** 2)
    return Component(name, points=pts, position=np.array([centre[0], centre[1], 0.0]), mass=mass, com=np.zeros(3),
                     inertia=mass * radius ** 2 * np.array([0.25, 0.25, 0.5]))


def snap_distance(ratio: float, distance: float, module: float, min_teeth: int = MIN_TEETH) -> tuple[float, int, int]:
    """(d, z1, z2): the shaft distance nearest ``distance`` that module ``module`` meshes for a
    negative ratio, d = m (z1 + z2) / 2 with z2 / z1 = 1 / |ratio| and both >= min_teeth."""
    q = _reduced(ratio)
    p1, p2 = q.denominator, q.numerator
    k = max(round(2 * distance / (module * (p1 + p2))), -(-min_teeth // min(p1, p2)))
    return module * k * (p1 + p2) / 2, k * p1, k * p2


def real_gears(type_name: str, p, module: float | None = None, min_teeth: int = MIN_TEETH) -> GearedAssembly:
    """The type's Assembly at parameters p (k,) with real gears of ``module`` (mm, mechanism units).

    ``module`` None: the largest module that meshes the drawn distance (negative ratios) or
    the drawn gear span (positive). A negative ratio needs p's distance to be a meshing one
    (``snap_distance``), else GearError naming the nearest.
    """
    mt = mech.get(type_name)
    if mt.gear_ratio is None:
        raise GearError(type_name, "ratio", "not a geared type")
    p = np.asarray(p, float)
    r, d, phi = float(mt.gear_ratio), float(p[0]), float(p[1])
    asm = mt.build(p)
    c1, c2 = np.zeros(2), d * np.array([np.cos(phi), np.sin(phi)])
    q = _reduced(r)
    if r < 0:
        z1, z2, m = teeth_for_ratio(q, d, module, min_teeth=min_teeth, min_module=0.0 if module else 1e-9)
    else:
        span = 2.0 * d / 3.0
        m = module if module is not None else teeth_for_ratio(q, span, None, min_teeth=min_teeth, min_module=1e-9)[2]
        k = max(round(2 * span / (m * (q.denominator + q.numerator))), -(-min_teeth // min(q.denominator, q.numerator)))
        z1, z2 = k * q.denominator, k * q.numerator
    gears = {"gear1": (c1, int(z1)), "gear2": (c2, int(z2))}
    comps = {c.name: c for c in asm.components}
    comps["gear1"] = _disc("gear1", c1, m * z1 / 2, comps["gear1"])
    comps["gear2"] = _disc("gear2", c2, m * z2 / 2, comps["gear2"])
    conns = list(asm.connections)
    meshes = [("gear1", "gear2")] if r < 0 else [("gear1", "idler"), ("idler", "gear2")]
    if r > 0:
        z3 = idler_teeth(c1, z1, c2, z2, m, min_teeth=min_teeth, clearance=CLEARANCE)
        c3 = idler_position(c1, m * z1 / 2, c2, m * z2 / 2, m * z3 / 2, side=1)
        gears["idler"] = (c3, int(z3))
        comps["idler"] = _disc("idler", c3, m * z3 / 2)
        conns += [Fixed("idler", free_phase=True), Phase("idler", "gear1", ratio=-z1 / z3)]
    names = [c.name for c in asm.components] + (["idler"] if r > 0 else [])
    out = dataclasses.replace(asm, components=[comps[n] for n in names], connections=conns)
    return GearedAssembly(out, float(m), gears, meshes)


@dataclasses.dataclass
class SnapCost:
    """What snapping to integer teeth cost: rms / max point-to-curve error (mm) of the target
    before the snap, right after it, and after re-optimizing with the teeth fixed."""

    params: np.ndarray  # (k,) mechanism units, re-optimized
    module: float  # mm in the world (after the placement scale)
    teeth: tuple
    rms: tuple  # (optimized, snapped, re-optimized)
    max_error: tuple


def snap_cost(type_name: str, params, similarity, target, module: float, maxiter: int = 60,
              time_limit: float | None = None) -> SnapCost:
    """Snap an optimized geared mechanism (params (k,), ``placement.Similarity``) to teeth of
    ``module`` (mm, world), re-optimize the other parameters with the distance and the placement
    fixed (Eq. 2 against ``target`` (m, 2) mm, no timing) and report the curve error at each step."""
    from mechhw.design.fit import curve_distance
    from mechhw.design.synthesis import optimize

    mt = mech.get(type_name)
    p = np.asarray(params, float).copy()
    target = np.asarray(target, float)
    s = float(similarity.scale)

    def err(pp):
        t = np.arange(720) / 720
        pts = similarity.apply(mt.trace(pp, t)[:, : target.shape[1]])
        dist = curve_distance(target, pts)
        return float(np.sqrt(np.mean(dist ** 2))), float(dist.max())

    e0 = err(p)
    if mt.gear_ratio < 0:  # the nearest meshing distance (of the four nearest) that gives a working mechanism
        q = _reduced(mt.gear_ratio)
        step = module / s * (q.numerator + q.denominator) / 2  # the distance per tooth multiple
        kmin = -(-MIN_TEETH // min(q.numerator, q.denominator))
        kf = p[0] / step
        ks = sorted({max(kmin, math.floor(kf) + j) for j in (-1, 0, 1, 2)}, key=lambda k: abs(k - kf))
        for k in ks:
            trial = p.copy()
            trial[0] = k * step
            if mt.check(trial) is None:
                p = trial
                break
        else:
            raise GearError(type_name, "distance", f"no shaft distance near {p[0] * s:.4g} mm that teeth of module "
                                                   f"{module:g} mm mesh at gives a working mechanism")
    snapped = p.copy()
    e1 = err(snapped)

    def build(q):
        return mt.build_fn(np.concatenate([[snapped[0]], q]))

    def feasible(q):
        return mt.check(np.concatenate([[snapped[0]], q]))

    if mt.gear_ratio < 0:
        res = optimize(build, snapped[1:], mt.lower[1:], mt.upper[1:], target, marker=mt.marker,
                       similarity=similarity, transform=False, feasible=feasible, maxiter=maxiter, outer=2,
                       time_limit=time_limit)
        if res.rms <= e1[0]:
            p = np.concatenate([[snapped[0]], res.params])
    e2 = err(p)
    g = real_gears(type_name, p, module / s)
    teeth = tuple(z for _, z in g.gears.values())
    return SnapCost(p, module, teeth, (e0[0], e1[0], e2[0]), (e0[1], e1[1], e2[1]))
