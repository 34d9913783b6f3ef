"""`mechhw export mjcf`: a design file in, a MuJoCo model (MJCF XML) out.

With ``check_rpm`` the export is checked before it is written: MuJoCo's inverse dynamics
of the exported model at that constant crank speed against mechhw's virtual-work driver
torque (``design.dynamics.driver_torque``) over one cycle, and the loop closure error
after one simulated turn. ``world_for_design`` builds the co-simulated plant of a design
for the simulated devices (``drivers.sim.world.World``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from mechhw.design.assembly import Assembly
from mechhw.errors import InputError, require
from mechhw.files.assembly import load_assembly
from mechhw.files.atomic import write_text
from mechhw.files.mjcf import MjcfModel, MjcfOptions, assembly_to_mjcf

__all__ = ["ExportResult", "TorqueCheck", "export_mjcf", "torque_check", "world_for_design"]


@dataclasses.dataclass
class TorqueCheck:
    """MuJoCo against mechhw at constant speed: torques (T,) N m at crank phases (T,) rev."""

    rpm: float
    phases: np.ndarray
    mujoco_Nm: np.ndarray
    mechhw_Nm: np.ndarray
    loop_error_m: float  # largest loop residual (connect, weld) after one turn held at rpm
    coupling_error_rad: float = 0.0  # largest gear-coupling residual then

    @property
    def peak_Nm(self) -> float:
        return float(np.max(np.abs(self.mechhw_Nm)))

    @property
    def max_dev_Nm(self) -> float:
        return float(np.max(np.abs(self.mujoco_Nm - self.mechhw_Nm)))

    def ok(self, rel: float = 0.02, abs_Nm: float = 1e-4) -> bool:
        """Agreement within ``rel`` of the peak or ``abs_Nm``, whichever is larger."""
        return self.max_dev_Nm <= max(rel * self.peak_Nm, abs_Nm)

    def summary(self) -> str:
        return (f"torque check at {self.rpm:g} rpm: MuJoCo vs mechhw max deviation {self.max_dev_Nm:.3g} N m "
                f"({100 * self.max_dev_Nm / max(self.peak_Nm, 1e-300):.3g} % of the {self.peak_Nm:.4g} N m peak); "
                f"loop closure {self.loop_error_m * 1e6:.3g} um, "
                f"gear couplings {self.coupling_error_rad * 1e6:.3g} urad")


@dataclasses.dataclass
class ExportResult:
    name: str
    out: Path
    model: MjcfModel
    check: TorqueCheck | None

    def summary(self) -> str:
        m = self.model
        s = (f"{self.name}: crank joint {m.crank_joint}, {sum(len(v) for v in m.joints.values())} joint(s), "
             f"{len(m.loops)} loop closure(s), {len(m.couplings)} gear coupling(s)"
             + (f" ({len(m.noncircular)} non-circular)" if m.noncircular else "") + f"; wrote {self.out}")
        if m.floored_mass:
            s += f"\nmassless parts given {MjcfOptions().min_mass * 1e6:g} mg: {', '.join(m.floored_mass)}"
        if self.check is not None:
            s += "\n" + self.check.summary()
        return s


def torque_check(asm, model: MjcfModel, rpm: float, steps: int = 360) -> TorqueCheck:
    """MuJoCo's required crank torque of ``model`` against mechhw's for ``asm`` at ``rpm``."""
    from mechhw.design.dynamics import driver_torque
    from mechhw.design.solver import cycle_phases, simulate
    from mechhw.drivers.sim.world import World

    world = World(model.xml, model.crank_joint)
    t = cycle_phases(steps)
    r = model.driver_ratio  # crank joint revolutions per input revolution
    _, tau_mj = world.required_torque(rpm * r, phases=r * t)
    ours = driver_torque(simulate(asm, t), rpm)
    tau_mj = tau_mj * np.sign(r)  # MuJoCo's along the joint's +z, mechhw's along the driver's rotation
    world.track(rpm * r, 60.0 / abs(rpm * r))
    return TorqueCheck(rpm, t, tau_mj, ours, *world.closure_error())


def export_mjcf(path, out, check_rpm: float | None = None) -> ExportResult:
    """Export the design file ``path`` to MJCF at ``out`` (written atomically, after the check)."""
    if check_rpm is not None and not check_rpm > 0:
        raise InputError("<command line>", "--check-rpm", f"must be > 0, got {check_rpm}")
    asm = load_assembly(path)
    model = assembly_to_mjcf(asm)
    check = torque_check(asm, model, check_rpm) if check_rpm is not None else None
    out = Path(out)
    write_text(out, model.xml)
    return ExportResult(asm.name, out, model, check)


def world_for_design(design, sim: dict | None = None):
    """The co-simulated MuJoCo plant of ``design`` (a design file's path, or an Assembly);
    ``sim`` holds the device file's ``[sim]`` imperfections World accepts
    (coulomb_friction_Nm, viscous_friction_Nm_s, backlash_deg, binding, torque_noise_Nm, seed).
    MissingExtra (extra ``sim``) without mujoco."""
    require("mujoco", "sim")
    from mechhw.drivers.sim.world import World

    keys = {"coulomb_friction_Nm", "viscous_friction_Nm_s", "backlash_deg", "binding", "torque_noise_Nm", "seed"}
    opts = {k: v for k, v in (sim or {}).items() if k in keys}
    model = assembly_to_mjcf(design if isinstance(design, Assembly) else load_assembly(design))
    return World(model.xml, model.crank_joint, **opts)
