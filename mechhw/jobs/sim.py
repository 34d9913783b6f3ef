"""`mechhw sim dxl`: a simulated Dynamixel bus on a pty, turning a crank load from a file.

The load file (``--load``: a torque CSV ``phase,torque_Nm`` or a design TOML) is turned
into a ``load(phase_rev, speed_rps)`` callable here and handed to the simulator, which
never reads design files itself.
"""

from __future__ import annotations

__all__ = ["serve_dxl"]


def serve_dxl(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load_path: str | None = None,
              ratio: float = 1.0, out=print) -> int:
    """Serve until SIGINT/SIGTERM; the first line printed is ``port: /dev/pts/N``."""
    from mechhw.drivers.sim import dxl_server
    from mechhw.jobs.drive import sim_load

    load = sim_load(load_path, "--load") if load_path else None
    return dxl_server.serve(model, ids=tuple(ids), baud=baud, load=load, ratio=ratio, out=out)
