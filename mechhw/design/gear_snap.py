"""Snapping a geared mechanism's gears to integer teeth on one module (lengths mm).

:func:`snap_options` lists the tooth counts that realize a gear ratio exactly near a fitted
pitch radius, with the shaft distance they need; :func:`min_distance` is the smallest shaft
distance at which a geared type's gears have ``MIN_TEETH`` or more.
"""

from __future__ import annotations

from mechhw.design import mechanisms as mech
from mechhw.errors import DesignError

MIN_TEETH = 17


def snap_options(ratio: float, distance: float, r1: float, module: float) -> list:
    """Teeth of a mechanism's gears for omega2/omega1 = ratio (exact) near pitch radius r1 (mm) at
    shaft distance (mm), with the shaft distance they need, nearest first: [((z1, z2), m (z1 + z2) / 2)]
    for a direct pair (negative ratio); [((z1, z2, z_idler), distance)] with an idler (positive)."""
    from fractions import Fraction

    from mechhw.design.gears.involute import idler_teeth

    q = Fraction(abs(ratio)).limit_denominator(100)  # r1 / r2 = |ratio|: z1 = k num, z2 = k den
    P, Q = q.numerator, q.denominator
    k_min = -(-MIN_TEETH // min(P, Q))
    if ratio < 0:
        k0 = max(k_min, round(2 * distance / (module * (P + Q))))
        ks = sorted({max(k_min, k0 + dk) for dk in (0, -1, 1, -2, 2)}, key=lambda k: abs(k - k0))
        return [((k * P, k * Q), module * k * (P + Q) / 2) for k in ks]
    out = []
    for k in range(max(k_min, round(2 * r1 / (module * P))), k_min - 1, -1):
        z1, z2 = k * P, k * Q
        if distance > module * (z1 + z2) / 2 + 2 * module + 1.0:
            out.append(((z1, z2, idler_teeth((0, 0), z1, (distance, 0), z2, module, MIN_TEETH)), distance))
        if len(out) == 3:
            break
    if not out:
        raise DesignError(f"gear pair of ratio {ratio:+g}: shafts {distance:.1f} mm apart leave no room for "
                          f"gears of {MIN_TEETH}+ teeth and an idler on module {module:g} mm")
    return out


def min_distance(type_name: str, module: float) -> float:
    """Smallest world shaft distance (mm) of a geared type whose gears have MIN_TEETH or more."""
    from fractions import Fraction

    ratio = mech.get(type_name).gear_ratio
    q = Fraction(abs(ratio)).limit_denominator(100)
    k = -(-MIN_TEETH // min(q.numerator, q.denominator))
    d = module * k * (q.numerator + q.denominator) / 2
    return d if ratio < 0 else d + 2 * module + 1.0 + module * MIN_TEETH
