"""Parameterized driving-mechanism types (paper Fig. 4, Sec. 4, 7.1) that build Assemblies.

Every type is a :class:`MechanismType`: a parameter vector ``p (k,)`` with names, bounds and a
default, a builder ``build(p) -> Assembly`` that draws the mechanism in world coordinates at
its drawn pose (input crank at world angle 0, pose left at zero, so each component's local
frame is the world frame of the drawn pose), a validity check ``check(p) -> str | None``
(``None`` = valid, otherwise the reason), the ``anchor(p)`` (world point of the input crank /
driving gear axis, used by the curve metric) and a closed-form ``trace(p, t) -> (n, 3)`` of the
attachment point, used by the checks and as a fast path for database exploration.

Conventions (all types):

* planar, in the world xy plane at z = 0; every pin axis is the local z axis; y is up and
  gravity is ``(0, -9.81, 0)`` m/s^2;
* lengths mm, angles rad, mass kg; the input is at the world origin (``anchor``) and turns
  counter-clockwise: crank angle ``= 2 pi t`` with t in revolutions;
* the attachment point is point ``P`` of some link (marker ``"P"``), given in that link's own
  frame by ``(u, v)``: origin at the link's base pin, ``u`` along the link, ``v`` to its left;
* assembly branch: every loop is closed with a fixed orientation (documented per type) at
  the drawn pose and, because ``check`` keeps every transmission angle at least
  ``MIN_TRANSMISSION`` away from 0 and pi at all phases, it never changes during a cycle;
  the solver starts from the drawn pose and so follows exactly this branch;
* masses: a bar weighs ``LINK_MASS_PER_MM`` (1 g per 10 mm), a ternary link is a rigid
  triangle of three bars, com at the length-weighted centre of its bars, inertia
  ``[0, 0, Izz]`` kg mm^2 (thin bars, about z through the com: all that planar motion uses);
  a gear is a ``GEAR_THICKNESS`` mm PLA disc of its pitch radius, com at its centre, inertia
  ``m r^2 (1/4, 1/4, 1/2)``; ground has no mass;
* gears: a component with points ``O`` (shaft centre) and ``pitch`` (on its pitch circle,
  at ``O + (r, 0, 0)`` in the drawn pose) has pitch radius ``r`` (:func:`gear_radii`), a point
  that survives the TOML round trip. A gear sits on a shaft (Fixed, free phase), which turns
  a component about its frame origin, so a gear's ``position`` is its shaft centre and its
  points are local to it (``O = 0``); every other component is drawn with pose zero. ``gear ratio = omega2 / omega1``, a Phase connection
  ``alpha_gear2 = ratio * alpha_gear1``; gear 1 carries the Driver. Negative ratios are an
  external pair at the shaft distance (``r1 + r2 = distance``); positive ratios need an idler:
  ``r1 + r2 = 2/3 distance`` leaving ``distance / 6`` for an idler on the line of centres
  (``gears.geared_types.real_gears`` gives the integer teeth and adds the idler; kinematically
  the Phase connection is exact).
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from mechhw.design.assembly import Assembly
# the per-type geometry and builders live in mechanism_library; re-exported here
from mechhw.design.mechanism_library import (  # noqa: F401
    CHECK_STEPS, FIVEBAR_ART, FIVEBAR_DOC, FIVEBAR_NAMES, FOURBAR_ART, FOURBAR_DOC, FOURBAR_NAMES, GEAR_RATIOS,
    GEAR_THICKNESS, GRAVITY, GSLIDER_ART, GSLIDER_DOC, GSLIDER_NAMES, JANSEN_ART, JANSEN_DOC, JANSEN_HOLY,
    JANSEN_MIN_TRANSMISSION, JANSEN_NAMES, LINK_MASS_PER_MM, MIN_SLOT_DISTANCE, MIN_TRANSMISSION, PLA_DENSITY,
    SLIDER_ART, SLIDER_DOC, SLIDER_NAMES, SLOT_END, _fivebar_build, _fivebar_check, _fivebar_trace, _fourbar_build,
    _fourbar_check, _fourbar_trace, _gslider_build, _gslider_check, _gslider_trace, _jansen_build, _jansen_check,
    _jansen_geom, _jansen_trace, _slider_build, _slider_check, _slider_trace, gear_radii, pitch_radii,
)
from mechhw.errors import AssemblyError



class InvalidParameters(AssemblyError):
    """A parameter vector that does not give a working mechanism (the reason says why)."""

    def __init__(self, type_name: str, reason: str):
        self.type_name, self.reason = type_name, reason
        super().__init__(f"{type_name}: {reason}")


@dataclasses.dataclass(frozen=True)
class MechanismType:
    """One parameterized mechanism type.

    ``lower, upper, default : (k,) float`` in the units of each parameter (mm or rad);
    ``doc`` explains each parameter. ``trace(p, t)`` maps ``p (k,)`` and ``t (n,)`` revolutions
    to the closed-form marker path ``(n, 3)`` mm; ``trace_batch(P (B, k), t)`` gives
    ``(B, n, 3)``. ``gear_ratio`` is omega_gear2 / omega_gear1 for the geared types.
    """

    name: str
    param_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    default: np.ndarray
    doc: dict[str, str]
    build_fn: Callable[[np.ndarray], Assembly]
    check_batch_fn: Callable[[np.ndarray], list[str | None]]
    trace_batch_fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    marker: str = "P"
    gear_ratio: float | None = None
    description: str = ""
    anchor_xy: tuple = (0.0, 0.0)  # world xy mm of the input's axis (the built-in types: the origin)
    definition: object = None  # the types.ParamType of a type defined in a file, None for a built-in

    @property
    def nparams(self) -> int:
        return len(self.param_names)

    def _p(self, p) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        if p.shape != (self.nparams,):
            raise ValueError(f"{self.name}: want {self.nparams} parameters {self.param_names}, got shape {p.shape}")
        return p

    def params(self, **overrides: float) -> np.ndarray:
        """The default vector with some parameters replaced by name."""
        p = self.default.copy()
        for k, v in overrides.items():
            if k not in self.param_names:
                raise KeyError(f"{self.name} has no parameter {k!r}; it has {self.param_names}")
            p[self.param_names.index(k)] = v
        return p

    def as_dict(self, p) -> dict[str, float]:
        return dict(zip(self.param_names, map(float, self._p(p))))

    def check(self, p) -> str | None:
        """``None`` if ``p`` gives a mechanism that assembles and moves over a whole cycle."""
        return self.check_batch(self._p(p)[None])[0]

    def check_batch(self, P) -> list[str | None]:
        """``P (B, k)`` -> one reason (or None) per row; vectorized over rows and phases."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        out: list[str | None] = [None] * len(P)
        outside = (P < self.lower) | (P > self.upper)
        for i in np.flatnonzero(outside.any(axis=1)):
            j = int(np.flatnonzero(outside[i])[0])
            out[i] = (f"parameter {self.param_names[j]} = {P[i, j]:.4g} outside its bounds "
                      f"[{self.lower[j]:.4g}, {self.upper[j]:.4g}]")
        rest = [i for i in range(len(P)) if out[i] is None]
        if rest:
            for i, r in zip(rest, self.check_batch_fn(P[rest])):
                out[i] = r
        return out

    def valid_batch(self, P) -> np.ndarray:
        """``(B,)`` bool: which rows of ``P (B, k)`` pass ``check``."""
        return np.array([r is None for r in self.check_batch(P)], dtype=bool)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lower, self.upper

    def build(self, p, checked: bool = True) -> Assembly:
        """The Assembly at its drawn pose; raises InvalidParameters if ``check`` fails.

        ``checked=False`` skips the check, for rows already screened by ``check_batch``.
        """
        p = self._p(p)
        if checked:
            reason = self.check(p)
            if reason is not None:
                raise InvalidParameters(self.name, reason)
        return self.build_fn(p)

    def build_batch(self, P) -> list[Assembly]:
        """Assemblies for the rows of P (B, k) that pass ``check_batch``; raises
        InvalidParameters naming the first row that does not."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        for i, reason in enumerate(self.check_batch(P)):
            if reason is not None:
                raise InvalidParameters(self.name, f"row {i}: {reason}")
        return [self.build_fn(self._p(p)) for p in P]

    def anchor(self, p) -> np.ndarray:
        """World position (3,) of the input crank / driving gear axis."""
        self._p(p)
        return np.array([self.anchor_xy[0], self.anchor_xy[1], 0.0])

    def trace(self, p, t) -> np.ndarray:
        """Closed-form marker path ``(n, 3)`` mm at phases ``t (n,)`` rev (no validity check)."""
        return self.trace_batch_fn(self._p(p)[None], np.asarray(t, dtype=float))[0]

    def trace_batch(self, P, t) -> np.ndarray:
        """``P (B, k)``, ``t (n,)`` -> ``(B, n, 3)``; NaN where a loop does not close."""
        return self.trace_batch_fn(np.atleast_2d(np.asarray(P, dtype=float)), np.asarray(t, dtype=float))

    def sample(self, rng: np.random.Generator, n: int, valid_only: bool = True, max_tries: int = 200) -> np.ndarray:
        """``(n, k)`` uniform draws within the bounds, keeping only valid ones if asked."""
        if not valid_only:
            return rng.uniform(self.lower, self.upper, size=(n, self.nparams))
        got: list[np.ndarray] = []
        for _ in range(max_tries):
            P = rng.uniform(self.lower, self.upper, size=(max(4 * n, 64), self.nparams))
            got.extend(P[self.valid_batch(P)])
            if len(got) >= n:
                return np.array(got[:n])
        raise RuntimeError(f"{self.name}: only {len(got)} valid samples of {n} in {max_tries} rounds")



# ===== registry ===============================================================================
def _arr(*v) -> np.ndarray:
    return np.array(v, dtype=float)


PI = np.pi


def _ratio_tag(r: float) -> str:
    return f"r{int(r)}"


def _make_types() -> dict[str, MechanismType]:
    types = {
        "fourbar": MechanismType(
            "fourbar", FOURBAR_NAMES,
            lower=_arr(3, 10, 10, 10, -PI, -60, -60), upper=_arr(30, 80, 80, 80, PI, 60, 60),
            # the contract example's crank-rocker (12, 35, 30, 40) and its coupler point
            default=_arr(12, 35, 30, 40, 0, 16.506712298, 11.292849468),
            doc=FOURBAR_DOC, build_fn=_fourbar_build, check_batch_fn=_fourbar_check,
            trace_batch_fn=_fourbar_trace, description="crank-rocker four-bar" + FOURBAR_ART),
        "crank_slider": MechanismType(
            "crank_slider", SLIDER_NAMES,
            lower=_arr(3, 20, -30, -PI, -40, -40), upper=_arr(30, 100, 30, PI, 120, 40),
            default=_arr(15, 50, 5, 0, 25, 10),
            doc=SLIDER_DOC, build_fn=_slider_build, check_batch_fn=_slider_check,
            trace_batch_fn=_slider_trace, description="offset crank-slider" + SLIDER_ART),
        "jansen": MechanismType(
            "jansen", JANSEN_NAMES, lower=JANSEN_HOLY * 0.93, upper=JANSEN_HOLY * 1.07,
            default=JANSEN_HOLY.copy(), doc=JANSEN_DOC, build_fn=_jansen_build,
            check_batch_fn=_jansen_check, trace_batch_fn=_jansen_trace,
            description="Theo Jansen's leg (holy numbers), marker at the foot" + JANSEN_ART),
    }
    for r in GEAR_RATIOS:
        name = f"geared_fivebar_{_ratio_tag(r)}"
        types[name] = MechanismType(
            name, FIVEBAR_NAMES,
            lower=_arr(20, -PI, 3, 3, -PI, 10, 10, -60, -60), upper=_arr(80, PI, 30, 30, PI, 100, 100, 100, 60),
            default=_arr(40, 0, 10, 10, PI / 2, 50, 45, 30, 15),
            doc=FIVEBAR_DOC, build_fn=_fivebar_build(r, name), check_batch_fn=_fivebar_check(r),
            trace_batch_fn=_fivebar_trace(r), gear_ratio=r,
            description=f"geared five-bar, gear ratio {r:+g}" + FIVEBAR_ART)
    for r in GEAR_RATIOS:
        name = f"geared_slider_{_ratio_tag(r)}"
        types[name] = MechanismType(
            name, GSLIDER_NAMES,
            lower=_arr(20, -PI, 3, 3, -PI, 20, -20, -40), upper=_arr(80, PI, 30, 30, PI, 150, 150, 40),
            default=_arr(40, 0, 12, 8, 0, 70, 60, 10),
            doc=GSLIDER_DOC, build_fn=_gslider_build(r, name), check_batch_fn=_gslider_check(r),
            trace_batch_fn=_gslider_trace(r), gear_ratio=r,
            description=f"geared slider, gear ratio {r:+g}" + GSLIDER_ART)
    return types


TYPES: dict[str, MechanismType] = _make_types()
#: the 8 geared types the motion database is built from (paper Sec. 7.1)
DATABASE_TYPES: tuple[str, ...] = tuple(n for n in TYPES if n.startswith("geared_"))
#: short names for the ratio -1 variants
ALIASES = {"geared_fivebar": "geared_fivebar_r-1", "geared_slider": "geared_slider_r-1"}


_FILE_TYPES: dict[str, MechanismType] = {}  # MechanismType fronts of the registered file-defined types


def get(name: str) -> MechanismType:
    """The mechanism type called ``name`` (or an alias), built in or defined in a file and
    registered (``types.register``: loading a database that holds it does); KeyError lists
    the known ones."""
    name = ALIASES.get(name, name)
    if name in TYPES:
        return TYPES[name]
    from mechhw.design import types as ty

    if name in ty._REGISTERED:
        if name not in _FILE_TYPES:
            _FILE_TYPES[name] = from_param_type(ty._REGISTERED[name])
        return _FILE_TYPES[name]
    known = list(TYPES) + list(ty._REGISTERED)
    raise KeyError(f"unknown mechanism type {name!r}; known: {', '.join(known)}")


def from_param_type(typ) -> MechanismType:
    """A MechanismType front of a file-defined ``types.ParamType``: its builder, check and
    traces are the general path's (plan and parameter matrix), there is no closed form."""
    return MechanismType(
        typ.name, typ.param_names, typ.lower.copy(), typ.upper.copy(), typ.default.copy(),
        {q.name: q.doc for q in typ.parameters}, build_fn=typ.build, check_batch_fn=typ.check_batch,
        trace_batch_fn=typ.trace_batch, marker=typ.marker, description=typ.description,
        anchor_xy=(float(typ.anchor[0]), float(typ.anchor[1])), definition=typ)
