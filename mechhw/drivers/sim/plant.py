"""The mechanism behind a simulated motor: the seam between motor physics and the world.

A simulated device (the servo in ``servo.py``) computes its motor's torque; a *plant* says
how the crank moves under it. The plant is handed to the simulator when the driver opens
(``open_driver(config, plant=...)``, built by mechhw.jobs from the design), so the drivers
never import the design and never read a design file.

The protocol (:class:`CrankPlant`), at the crank, SI units, crank angle ``q`` in rad:

* ``attach(armature_kgm2, q0_rad, w0_rad_s)``: once, before the first step. The motor's own
  rotor and gearbox inertia, reflected to the crank, is rigidly coupled to the crank
  (for MuJoCo: the crank joint's ``armature``); the crank starts at ``q0`` turning at ``w0``.
* ``step(dt_s, drive_Nm, damping_Nms, coulomb_Nm)``: advance the simulated time by ``dt``
  while the motor applies, at the crank,
  ``tau(w) = drive_Nm - damping_Nms * w - coulomb_Nm * sign(w)`` (N m). The motor's torque
  is affine in the speed over one step (back-EMF and viscous friction in ``damping``), so a
  plant may integrate it implicitly (MuJoCo: joint ``damping`` with the implicit integrator);
  Coulomb friction holds the crank at rest while the net torque stays below
  ``coulomb_Nm`` (MuJoCo: the joint's ``frictionloss``).
* ``q`` (rad) and ``w`` (rad/s): the crank's state after the last step, read by the motor.
  Setting ``q`` moves the crank there (tests place it by hand).

Time only advances through ``step``: the simulator owns the clock, so a plant is stepped in
simulated time and is deterministic for a given sequence of steps. A co-simulated physics
world (MuJoCo: the design exported to MJCF, motor torque in, crank motion out) implements
these three members and replaces :class:`LoadCrank` with no change to the drivers above.

:class:`LoadCrank` is the built-in plant: a rigid crank of inertia ``inertia_kgm2`` whose
mechanism needs ``load(phase_rev, speed_rps)`` N m to keep turning (a ``LoadTorque``,
positive opposes positive rotation).
"""

from __future__ import annotations

import math
from typing import Callable, Protocol, runtime_checkable

#: load(crank_phase_rev, crank_speed_rps) -> torque (N m at the crank) the motor must supply
#: to keep the crank turning; positive opposes positive rotation.
LoadTorque = Callable[[float, float], float]

TWO_PI = 2.0 * math.pi


@runtime_checkable
class CrankPlant(Protocol):
    """What a simulated motor turns (see the module docstring for the contract)."""

    q: float
    w: float

    def attach(self, armature_kgm2: float, q0_rad: float, w0_rad_s: float) -> None: ...

    def step(self, dt_s: float, drive_Nm: float, damping_Nms: float, coulomb_Nm: float) -> None: ...


class LoadCrank:
    """Built-in plant: a rigid crank with a load torque of its phase and speed.

    Semi-implicit Euler: the speed-proportional terms are implicit (stable for the motor's
    stiff electrical damping), the load explicit, the angle from the new speed
    (symplectic: stable with spring-like loads).
    """

    def __init__(self, load: LoadTorque | None = None, inertia_kgm2: float = 0.0):
        self.load = load
        self.inertia_kgm2 = float(inertia_kgm2)
        self.armature_kgm2 = 0.0
        self.q = 0.0
        self.w = 0.0

    def attach(self, armature_kgm2: float, q0_rad: float, w0_rad_s: float) -> None:
        self.armature_kgm2 = float(armature_kgm2)
        self.q, self.w = float(q0_rad), float(w0_rad_s)

    def load_torque(self) -> float:
        """The load now (N m at the crank)."""
        if self.load is None:
            return 0.0
        return float(self.load(self.q / TWO_PI, self.w / TWO_PI))

    def step(self, dt_s: float, drive_Nm: float, damping_Nms: float, coulomb_Nm: float) -> None:
        J = self.armature_kgm2 + self.inertia_kgm2
        drive = drive_Nm - self.load_torque()
        w = self.w
        if w == 0.0 and abs(drive) <= coulomb_Nm:
            w_new = 0.0
        else:
            sgn = math.copysign(1.0, w if w != 0.0 else drive)
            w_new = (J * w + dt_s * (drive - coulomb_Nm * sgn)) / (J + dt_s * damping_Nms)
            if w != 0.0 and w_new * w < 0 and abs(drive) <= coulomb_Nm:
                w_new = 0.0  # Coulomb friction stops, it does not reverse
        self.q += w_new * dt_s
        self.w = w_new


def as_plant(plant_or_load) -> CrankPlant:
    """A CrankPlant from a plant, a LoadTorque callable, or None (a free crank)."""
    if plant_or_load is None or callable(plant_or_load) and not isinstance(plant_or_load, CrankPlant):
        return LoadCrank(plant_or_load)
    if isinstance(plant_or_load, CrankPlant):
        return plant_or_load
    raise TypeError(f"not a crank plant or a load callable: {plant_or_load!r}")
