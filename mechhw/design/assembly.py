"""The readable user model of an assembly (paper Sec. 3.1): components and connections.

Lengths are millimetres, angles radians, masses kilograms, gravity m/s^2. The solver
compiles an Assembly once into flat arrays (``mechhw.design.solver.compile_assembly``)
and never looks at these dataclasses in its inner loops.

A component's state is the paper's 6-vector ``s = (T, gamma, beta, alpha)``: world
position of its local origin and the Euler angles of ``R = Rx(gamma) Ry(beta) Rz(alpha)``;
``alpha``, the rotation about the local z axis, is the component's *phase*. With points
given in world coordinates and the pose left at zero, the local frame is the world frame
of the drawn pose.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Union

import numpy as np

Z_AXIS = (0.0, 0.0, 1.0)


def _vec(v, n=3) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(n)
    return a


@dataclasses.dataclass
class Component:
    """A rigid body with named local points and optional mass properties."""

    name: str
    points: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    position: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    euler: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # gamma, beta, alpha (rad)
    mass: float = 0.0  # kg
    com: np.ndarray | None = None  # local, mm; default: mean of the points
    inertia: np.ndarray | None = None  # principal moments about com along local axes, kg mm^2
    fixed: bool = False  # shorthand for a Fixed connection at the initial pose

    def __post_init__(self):
        self.points = {k: _vec(v) for k, v in self.points.items()}
        self.position = _vec(self.position)
        self.euler = _vec(self.euler)
        if self.com is not None:
            self.com = _vec(self.com)
        if self.inertia is not None:
            self.inertia = _vec(self.inertia)

    def centre_of_mass(self) -> np.ndarray:
        if self.com is not None:
            return self.com
        if self.points:
            return np.mean(list(self.points.values()), axis=0)
        return np.zeros(3)


@dataclasses.dataclass(frozen=True)
class PointRef:
    """``component.point``."""

    component: str
    point: str

    def __str__(self) -> str:
        return f"{self.component}.{self.point}"


@dataclasses.dataclass
class Pin:
    """Hinge: the two points coincide and the two local axes align (6 rows, 5 DOF)."""

    a: PointRef
    b: PointRef
    axis: np.ndarray = dataclasses.field(default_factory=lambda: np.array(Z_AXIS))  # local, both sides

    def __post_init__(self):
        self.axis = _vec(self.axis)


@dataclasses.dataclass
class PointOnLine:
    """Point ``a`` lies on the line through ``b`` along ``direction`` (local to b's component).

    ``lock_rotation`` adds the 3 axis-alignment rows of a pin, so two of these between the
    same pair make a prismatic joint.
    """

    a: PointRef
    b: PointRef
    direction: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lock_rotation: bool = False
    axis: np.ndarray = dataclasses.field(default_factory=lambda: np.array(Z_AXIS))

    def __post_init__(self):
        self.direction = _vec(self.direction)
        self.axis = _vec(self.axis)


@dataclasses.dataclass
class Phase:
    """Gear contact: ``alpha_a = offset + ratio * alpha_b``, or ``offset + profile(alpha_b)``.

    ``profile`` maps an array of angles (rad) to ``(f, df/dalpha)``: the non-circular gear
    pairs of paper Sec. 4.3 plug in here.
    """

    a: str
    b: str
    ratio: float = -1.0
    offset: float = 0.0  # rad
    profile: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None


@dataclasses.dataclass
class Fixed:
    """Fixed state ``s = s_d`` (6 rows, or 5 with the phase free: a shaft)."""

    component: str
    free_phase: bool = False
    state: np.ndarray | None = None  # default: the component's initial pose

    def __post_init__(self):
        if self.state is not None:
            self.state = _vec(self.state, 6)


@dataclasses.dataclass
class Driver:
    """The input driver: ``alpha = offset + ratio * 2 pi t``, t in revolutions of the input."""

    component: str
    ratio: float = 1.0
    offset: float = 0.0  # rad


Connection = Union[Pin, PointOnLine, Phase, Fixed, Driver]


@dataclasses.dataclass
class Marker:
    name: str
    point: PointRef


@dataclasses.dataclass
class Assembly:
    """Components, connections and traced markers; one input driver moves everything."""

    name: str
    components: list[Component]
    connections: list[Connection]
    markers: list[Marker] = dataclasses.field(default_factory=list)
    gravity: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # m/s^2, world

    def __post_init__(self):
        self.gravity = _vec(self.gravity)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)

    def index(self) -> dict[str, int]:
        return {c.name: i for i, c in enumerate(self.components)}

    def all_connections(self) -> list[Connection]:
        """The connections plus the Fixed ones implied by ``Component.fixed``."""
        extra = [Fixed(c.name) for c in self.components if c.fixed]
        return list(self.connections) + extra

    def drivers(self) -> list[Driver]:
        return [c for c in self.connections if type(c) is Driver]

