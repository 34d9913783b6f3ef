"""`mechhw sim dxl`: a simulated Dynamixel bus on a pty, turning a crank load from a file.

The load file (``--load``) is turned into a crank plant here and handed to the simulator,
which never reads design files itself: a design TOML becomes its MuJoCo model
(``export.world_for_design``) when mujoco is installed, else its predicted load; a torque
CSV ``phase,torque_Nm`` becomes a ``load(phase_rev, speed_rps)`` callable.
"""

from __future__ import annotations

import importlib.util

__all__ = ["serve_dxl"]


def serve_dxl(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load_path: str | None = None,
              ratio: float = 1.0, out=print) -> int:
    """Serve until SIGINT/SIGTERM; the first line printed is ``port: /dev/pts/N``."""
    from mechhw.drivers.sim import dxl_server
    from mechhw.jobs.drive import sim_load

    if load_path and str(load_path).lower().endswith(".toml") and importlib.util.find_spec("mujoco") is not None:
        from mechhw.jobs.export import world_for_design

        load = world_for_design(load_path)  # the design exported to MuJoCo, not its own prediction
    else:
        load = sim_load(load_path, "--load") if load_path else None
    return dxl_server.serve(model, ids=tuple(ids), baud=baud, load=load, ratio=ratio, out=out)
