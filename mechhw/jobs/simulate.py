"""`mechhw simulate`: an assembly file in; markers.csv, torque.csv, trace.png (and cycle.gif) out.

Everything is computed in memory first and written only when all of it succeeded (one
atomic write), so a bad file or an assembly that cannot be simulated leaves nothing behind.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from mechhw.design.dynamics import driver_torque
from mechhw.design.solver import Trajectory, cycle_phases, simulate
from mechhw.errors import InputError
from mechhw.files.assembly import load_assembly
from mechhw.files.atomic import write_all
from mechhw.files.series import markers_csv, torque_csv

__all__ = ["SimulationResult", "simulate_file"]


@dataclasses.dataclass
class SimulationResult:
    """What `mechhw simulate` computed and wrote; torque (T,) N m at ``rpm``."""

    name: str
    out: Path
    trajectory: Trajectory
    torque: np.ndarray
    rpm: float
    files: list[Path]

    def summary(self) -> str:
        tr = self.trajectory
        return (
            f"{self.name}: {len(tr.phases)} steps, {len(tr.model.comp_names)} components, "
            f"{len(tr.model.marker_names)} marker(s); driver torque at {self.rpm:g} rpm "
            f"{self.torque.min():.4g} .. {self.torque.max():.4g} N m; wrote "
            + ", ".join(str(f) for f in self.files)
        )


def simulate_file(path, steps: int = 360, rpm: float = 10.0, out="out", gif: bool = False) -> SimulationResult:
    """Simulate the assembly file ``path`` over ``steps`` phases of one cycle and write into ``out``:
    markers.csv, torque.csv (at ``rpm``), trace.png and, with ``gif``, cycle.gif. All or nothing."""
    from mechhw.render.trace import trace_png

    if steps < 2:
        raise InputError(path, "--steps", f"must be >= 2, got {steps}")
    if not rpm > 0:
        raise InputError(path, "--rpm", f"must be > 0, got {rpm}")
    asm = load_assembly(path)
    tr = simulate(asm, cycle_phases(steps))
    tau = driver_torque(tr, rpm)
    out = Path(out)
    files = {out / "markers.csv": markers_csv(tr).encode(), out / "torque.csv": torque_csv(tr.phases, tau).encode(),
             out / "trace.png": trace_png(tr)}
    if gif:
        from mechhw.render.animation import cycle_gif

        files[out / "cycle.gif"] = cycle_gif(tr)
    write_all(files)
    return SimulationResult(asm.name, out, tr, tau, rpm, list(files))
