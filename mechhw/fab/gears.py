"""Gear solids: any closed 2-D tooth outline plus a bore; involute spur gears from the print profile.

``spur_shape`` asks ``mechhw.design.gears.involute`` for the exact tooth outline with the
profile's backlash and tip clearance, and gives the ``GearShape`` that ``build_parts`` turns
into a part. ``gear_solid`` takes any outline (non-circular gears included).
"""

from __future__ import annotations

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
