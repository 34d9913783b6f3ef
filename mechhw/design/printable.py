"""Printable-geometry limits of a geared mechanism, derived from a print profile (all lengths mm).

A crank pin rides on a gear beside the gear's shaft. Under (or over) the gear the pin's
retaining head and the shaft's own head can sit at the same height, side by side, so the pin
must be at least ``head_radius + shaft head radius + clearance`` from the axis; inside the
gear the pin's hole and the shaft's bore need ``min_wall`` of plastic between them.
:func:`crank_problem` applies that bound to the world crank radii of a placed geared type, and an
upper one: the pin's head stays inside the tip circle of the gear meshing with its own.
"""

from __future__ import annotations

import numpy as np

from mechhw.design.printing import DEFAULT_PROFILE, PrintProfile


def part_clearance(profile: PrintProfile) -> float:
    """Gap (mm) between two parts that share a layer: twice the pin clearance, at least 0.5 mm."""
    return max(0.5, 2.0 * profile.pin_clearance)


def shaft_head_radius(profile: PrintProfile) -> float:
    """Radius (mm) of a shaft's retaining head and cap."""
    return profile.bearing_radius + profile.head_margin


def min_crank_radius(profile: PrintProfile | None = None) -> float:
    """Smallest distance (mm) from a gear's axis to a crank pin on it that can be printed."""
    prof = profile or DEFAULT_PROFILE
    heads = prof.head_radius + shaft_head_radius(prof) + part_clearance(prof)
    holes = prof.pin_hole_radius + prof.bearing_radius + prof.min_wall
    return float(max(heads, holes))


def crank_indices(param_names) -> list[int]:
    """Indices of a type's crank-radius parameters (``crank1``, ``crank2``, ...)."""
    return [i for i, n in enumerate(param_names) if n.startswith("crank")]


def max_crank_radii(type_name: str, p: np.ndarray, scale: float, module: float,
                    profile: PrintProfile | None = None) -> np.ndarray:
    """Largest world radius (mm) of each crank pin of a placed geared type, one per crank
    parameter: the pin's head with clearance must stay inside the tip circle of every gear that
    meshes with the pin's gear (``pitch radius - module`` from its axis)."""
    from mechhw.design import mechanisms as mech

    prof = profile or DEFAULT_PROFILE
    mt = mech.get(type_name)
    r = scale * np.array(mech.pitch_radii(mt.gear_ratio, float(p[0])))
    if mt.gear_ratio > 0:  # teeth snapped beside an idler may make the gears up to half a module smaller
        r = r - 0.5 * module
    return r - module - prof.head_radius - part_clearance(prof)


def crank_problem(type_name: str, p: np.ndarray, scale: float, module: float,
                  profile: PrintProfile | None = None) -> str | None:
    """``None`` if every crank pin of a geared type's parameters ``p (k,)`` placed at ``scale``
    prints beside its gear's shaft and clears the meshing gears (module mm), else why."""
    from mechhw.design import mechanisms as mech

    names = mech.get(type_name).param_names
    need = min_crank_radius(profile)
    most = max_crank_radii(type_name, p, scale, module, profile)
    for i, top in zip(crank_indices(names), most):
        r = float(scale * p[i])
        if r < need - 1e-9:
            return (f"{names[i]}: crank pin {r:.1f} mm from its gear's axis, under the {need:.1f} mm "
                    "its head and the shaft's head need")
        if r > top + 1e-9:
            return (f"{names[i]}: crank pin {r:.1f} mm from its gear's axis, its head reaching past the "
                    f"{top:.1f} mm that the meshing gear's teeth leave")
    return None


def lift_cranks(param_names, p: np.ndarray, scale: float, profile: PrintProfile | None = None) -> np.ndarray:
    """A copy of ``p (k,)`` with every crank radius under :func:`min_crank_radius` (world, at
    ``scale``) raised to 2 % above it: a start for a fit that must keep its pins printable."""
    q = np.array(p, float)
    need = 1.02 * min_crank_radius(profile) / scale
    for i in crank_indices(param_names):
        q[i] = max(q[i], need)
    return q


def printable_start(type_name: str, p: np.ndarray, scale: float, module: float,
                    profile: PrintProfile | None = None) -> np.ndarray:
    """``p`` of a database match with its cranks lifted (:func:`lift_cranks`) when the lifted
    mechanism still passes its type's check, else ``p`` unchanged (the fit's check rejects it)."""
    from mechhw.design import mechanisms as mech

    mt = mech.get(type_name)
    if crank_problem(type_name, p, scale, module, profile) is None:
        return np.asarray(p, float)
    q = lift_cranks(mt.param_names, p, scale, profile)
    ok = mt.check(q) is None and crank_problem(type_name, q, scale, module, profile) is None
    return q if ok else np.asarray(p, float)


def crank_lower_bounds(param_names, free: list[int], theta: np.ndarray, profile: PrintProfile | None = None,
                       headroom: float = 1.02) -> np.ndarray:
    """Lower bounds (len(theta),) for a fit over ``theta = [free parameters, log scale, ...]``:
    each free crank parameter at least ``headroom`` x :func:`min_crank_radius` over the current
    scale (the headroom covers the scale's change during the fit); -inf elsewhere."""
    lo = np.full(len(theta), -np.inf)
    s = float(np.exp(theta[len(free)]))
    for i in crank_indices(param_names):
        if i in free:
            lo[free.index(i)] = headroom * min_crank_radius(profile) / s
    return lo
