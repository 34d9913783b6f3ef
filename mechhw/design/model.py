"""Compile an Assembly once into flat arrays: topology (shared) + parameters (batched).

A ``Model`` holds index arrays that describe which component and local point every
constraint row refers to; it is the same for every assembly of one topology. The numeric
data (local points, axes, ratios, masses, initial poses) lives in ``Params`` with a
leading batch axis ``B``, so thousands of parameter sets of one mechanism type are
solved at once.

Constraint rows, in order (paper Sec. 3.1):
  pin (6 each: point difference, axis difference), point_on_line (3, +3 with
  lock_rotation), phase (1), fixed (6, or 5 with free phase), driver (1).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.design.assembly import Assembly
from mechhw.design.kinds import KINDS, kind_of
from mechhw.errors import AssemblyError

_DOF_NAMES = ("x", "y", "z", "gamma (about x)", "beta (about y)", "alpha (phase, about z)")


@dataclasses.dataclass
class Params:
    """Numeric data of B assemblies of one topology. Lengths mm, angles rad."""

    points: np.ndarray  # (B, P, 3) local coordinates of every referenced point
    pin_axis: np.ndarray  # (B, npin, 3) local, both sides
    pol_dir: np.ndarray  # (B, npol, 3) unit, local to the line's component
    pol_axis: np.ndarray  # (B, npol, 3) lock axis, local both sides
    ph_ratio: np.ndarray  # (B, nph)
    ph_offset: np.ndarray  # (B, nph)
    fx_state: np.ndarray  # (B, nfix, 6)
    drv_ratio: np.ndarray  # (B, ndrv)
    drv_offset: np.ndarray  # (B, ndrv)
    state0: np.ndarray  # (B, N, 6) drawn pose
    mass: np.ndarray  # (B, N) kg
    com: np.ndarray  # (B, N, 3) local mm
    inertia: np.ndarray  # (B, N, 3) principal moments about com, local axes, kg mm^2
    gravity: np.ndarray  # (B, 3) m/s^2

    @property
    def batch(self) -> int:
        return self.points.shape[0]

    def take(self, idx) -> "Params":
        """The parameter sets ``idx`` (index array or slice) as a new Params."""
        return Params(**{f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(self)})


@dataclasses.dataclass(eq=False)
class Model:
    """Topology of an assembly, compiled once. ``params`` has batch size B.

    A plain value: nothing is cached on it (the solver keeps what it derives in
    ``solver.prepare``); models compare and hash by identity.
    """

    name: str
    comp_names: list[str]
    point_names: list[str]  # "comp.point" per row of Params.points
    point_comp: np.ndarray  # (P,) component of each point
    # pins
    pin_a: np.ndarray  # (npin,) point index on side a
    pin_b: np.ndarray
    # point on line
    pol_a: np.ndarray  # point index of the pin
    pol_b: np.ndarray  # point index of the line's base point
    pol_lock: np.ndarray  # (npol,) bool
    # phase
    ph_a: np.ndarray  # component index
    ph_b: np.ndarray
    ph_profile: list  # per phase connection: None or callable f(alpha)->(f, df)
    # fixed
    fx_comp: np.ndarray
    fx_free_phase: np.ndarray  # bool
    # drivers
    drv_comp: np.ndarray
    # markers
    marker_names: list[str]
    marker_point: np.ndarray  # point index
    # bookkeeping for messages: per constraint row, its connection label
    row_labels: list[str]
    params: Params
    planar: bool = False
    fixed_comps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))
    # per connection kind (kinds.KINDS name), the labels of its connections in compile order
    conn_labels: dict = dataclasses.field(default_factory=dict)

    def chartable(self) -> np.ndarray:
        """(N,) bool: components whose tilt may be folded into a chart (no fixed-state rows:
        those compare plain Euler angles, so fixed and shaft-mounted bodies keep theirs)."""
        return ~np.isin(np.arange(self.n_comp), self.fx_comp)

    @property
    def n_comp(self) -> int:
        return len(self.comp_names)

    @property
    def n_rows(self) -> int:
        return len(self.row_labels)

    def with_params(self, params: Params) -> "Model":
        return dataclasses.replace(self, params=params)

    def dof_name(self, col: int) -> str:
        return f"{self.comp_names[col // 6]}: {_DOF_NAMES[col % 6]}"

    def signature(self) -> tuple:
        """What two assemblies must share to be batched together."""
        arrays = [getattr(self, f) for kind in KINDS.values() for f in kind.model_fields
                  if isinstance(getattr(self, f), np.ndarray)] + [self.marker_point]
        return (tuple(self.comp_names), tuple(self.point_names), tuple(len(a) for a in arrays),
                b"".join(np.ascontiguousarray(a).tobytes() for a in arrays))


def euler_matrix(g: float, b: float, a: float) -> np.ndarray:
    cg, sg, cb, sb, ca, sa = np.cos(g), np.sin(g), np.cos(b), np.sin(b), np.cos(a), np.sin(a)
    rx = np.array([[1, 0, 0], [0, cg, -sg], [0, sg, cg]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-12:
        raise AssemblyError(f"{what}: zero-length vector")
    return v / n


class _Context:
    """What a kind's ``compile`` needs: point and component indices, unit vectors, errors."""

    def __init__(self, asm: Assembly):
        self.asm = asm
        self.comp_idx = asm.index()
        self.point_names: list[str] = []
        self.point_local: list[np.ndarray] = []
        self.point_comp: list[int] = []
        self.point_idx: dict[tuple[str, str], int] = {}

    @staticmethod
    def fail(msg: str):
        raise AssemblyError(msg)

    unit = staticmethod(_unit)

    def pref(self, ref, where: str) -> int:
        key = (ref.component, ref.point)
        if key in self.point_idx:
            return self.point_idx[key]
        if ref.component not in self.comp_idx:
            raise AssemblyError(f"{where}: unknown component '{ref.component}'")
        comp = self.asm.components[self.comp_idx[ref.component]]
        if ref.point not in comp.points:
            raise AssemblyError(f"{where}: component '{ref.component}' has no point '{ref.point}'")
        self.point_idx[key] = len(self.point_names)
        self.point_names.append(f"{ref.component}.{ref.point}")
        self.point_local.append(comp.points[ref.point])
        self.point_comp.append(self.comp_idx[ref.component])
        return self.point_idx[key]

    def cref(self, name: str, where: str) -> int:
        if name not in self.comp_idx:
            raise AssemblyError(f"{where}: unknown component '{name}'")
        return self.comp_idx[name]


def compile_assembly(asm: Assembly) -> Model:
    """Compile one Assembly into a Model with batch size 1."""
    cx = _Context(asm)
    if len(cx.comp_idx) != len(asm.components):
        raise AssemblyError("two components share a name")
    entries: dict[str, list] = {name: [] for name in KINDS}
    labels: dict[str, list[str]] = {name: [] for name in KINDS}
    rows_of: dict[str, list[str]] = {name: [] for name in KINDS}  # spatial rows, grouped by kind
    for k, c in enumerate(asm.all_connections()):
        kind = kind_of(c)
        label = kind.label(c, k)
        entry = kind.compile(c, cx, label)
        entries[kind.name].append(entry)
        labels[kind.name].append(label)
        rows_of[kind.name] += [label] * kind.spatial_rows(entry)
    if not entries["driver"]:
        raise AssemblyError("no input driver: add a connection of type 'driver'")
    marker_point = [cx.pref(m.point, f"marker {m.name}") for m in asm.markers]
    rows = [lab for name in KINDS for lab in rows_of[name]]  # in table order

    n = len(asm.components)
    com = np.array([c.centre_of_mass() for c in asm.components]).reshape(n, 3)
    inertia = np.array([c.inertia if c.inertia is not None else np.zeros(3) for c in asm.components]).reshape(n, 3)
    state0 = np.array([np.concatenate([c.position, c.euler]) for c in asm.components]).reshape(n, 6)
    model_fields, param_fields = {}, {}
    for name, kind in KINDS.items():
        mf, pf = kind.arrays(entries[name])
        model_fields.update(mf)
        param_fields.update(pf)

    def arr(xs, shape):
        return np.asarray(xs, dtype=float).reshape((1,) + shape)

    params = Params(
        points=arr(cx.point_local, (len(cx.point_local), 3)),
        state0=state0[None],
        mass=arr([c.mass for c in asm.components], (n,)),
        com=com[None],
        inertia=inertia[None],
        gravity=arr(asm.gravity, (3,)),
        **param_fields,
    )
    model = Model(
        name=asm.name,
        comp_names=[c.name for c in asm.components],
        point_names=cx.point_names,
        point_comp=np.asarray(cx.point_comp, dtype=int),
        marker_names=[m.name for m in asm.markers],
        marker_point=np.asarray(marker_point, dtype=int),
        row_labels=rows,
        params=params,
        conn_labels=labels,
        **model_fields,
    )
    model.fixed_comps = np.unique(model.fx_comp[~model.fx_free_phase]) if len(model.fx_comp) else np.zeros(0, int)
    model.planar = is_planar(model, params)
    return model


def compile_batch(assemblies: list[Assembly]) -> Model:
    """Compile assemblies of one topology into one Model with batch size B."""
    models = [compile_assembly(a) for a in assemblies]
    return stack_models(models)


def stack_models(models: list[Model]) -> Model:
    first = models[0]
    sig = first.signature()
    for m in models[1:]:
        if m.signature() != sig:
            raise AssemblyError(f"assembly '{m.name}' has a different topology from '{first.name}'")
    fields = {f.name: np.concatenate([getattr(m.params, f.name) for m in models]) for f in dataclasses.fields(Params)}
    params = Params(**fields)
    return dataclasses.replace(first, params=params, planar=all(m.planar for m in models))


def is_planar(model: Model, p: Params) -> bool:
    """True when every body moves in the world xy plane: the (x, y, alpha) fast path is exact.

    Requires: no initial tilt (gamma = beta = 0), and each connection kind's own condition
    (``kinds``): every pin and lock axis along +-z, every line direction in the xy plane, the
    two ends of every pin (and point and line of every point_on_line) at the same world
    height in the drawn pose, and fixed states untilted. Profile phase connections are fine.
    """
    if np.any(np.abs(np.sin(p.state0[..., 3:5])) > 1e-9):
        return False
    z = p.state0[:, model.point_comp, 2] + p.points[..., 2]  # (B, P) world heights (no tilt)
    return all(kind.planar_ok(model, p, z) for kind in KINDS.values() if kind.count(model))
