"""`mechhw sim dxl`: a simulated Dynamixel bus on a pty, turning a crank load from a file.

The load file (``--load``) is turned into a crank plant here and handed to the simulator,
which never reads design files itself: a design TOML becomes its MuJoCo model
(``export.world_for_design``) when mujoco is installed, else its predicted load; a torque
CSV ``phase,torque_Nm`` becomes a ``load(phase_rev, speed_rps)`` callable.
"""

from __future__ import annotations

import importlib.util

__all__ = ["serve_dxl", "serve_dxl_tcp", "serve_stepper"]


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


def _serve_until_signal(port: str, tcp: int | None, baud: int, out, check=lambda: None) -> int:
    """Print ``port: ...`` (and ``tcp: socket://...``), then wait for SIGINT/SIGTERM."""
    import signal
    import threading

    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    bridge = None
    try:
        out(f"port: {port}", flush=True)
        if tcp is not None:
            from mechhw.drivers.sim.tcp import TcpBridge

            bridge = TcpBridge(port, tcp, baud)
            out(f"tcp: {bridge.url}", flush=True)
        while not stop.wait(0.2):
            check()
    finally:
        if bridge is not None:
            bridge.close()
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def serve_dxl_tcp(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load_path: str | None = None,
                  ratio: float = 1.0, tcp: int | None = None, out=print) -> int:
    """``serve_dxl`` that also listens on ``127.0.0.1:tcp`` (``socket://``) when ``tcp`` is given."""
    if tcp is None:
        return serve_dxl(model, ids, baud, load_path, ratio, out)
    from mechhw.drivers.sim import dxl_server
    from mechhw.jobs.drive import sim_load

    if load_path and str(load_path).lower().endswith(".toml") and importlib.util.find_spec("mujoco") is not None:
        from mechhw.jobs.export import world_for_design

        load = world_for_design(load_path)
    else:
        load = sim_load(load_path, "--load") if load_path else None
    with dxl_server.start_sim(model, ids=tuple(ids), baud=baud, load=load, ratio=ratio) as srv:
        def check():
            if srv.error is not None:
                raise srv.error

        return _serve_until_signal(srv.port, tcp, baud, out, check)


def serve_stepper(load_path: str | None = None, pull_out_Nm: float = 0.0, no_load_rpm: float = 600.0,
                  steps_per_rev: int = 200, microsteps: int = 16, tcp: int | None = None, out=print) -> int:
    """Our stepper firmware under simavr on a pty until SIGINT/SIGTERM; first line ``port: /dev/pts/N``.

    ``load_path`` (a design TOML): its crank load, with ``pull_out_Nm`` (motor N m at
    standstill, linear to 0 at ``no_load_rpm``) the harness misses the steps the load does not
    let through.
    """
    from mechhw.drivers.sim.stepper_sim import StepperSim
    from mechhw.errors import InputError

    load = None
    if load_path:
        if not str(load_path).lower().endswith(".toml"):
            raise InputError("--load", "load", f"{load_path}: expected a design .toml")
        from mechhw.design.schedule import Dynamics1D
        from mechhw.design.solver import simulate
        from mechhw.files.assembly import load_assembly

        dyn = Dynamics1D(simulate(load_assembly(load_path), steps=360))
        load = (dyn.G, 0.5 * dyn.dM)
    if pull_out_Nm < 0:
        raise InputError("--pull-out", "", f"must be >= 0 N m, got {pull_out_Nm}")
    with StepperSim(steps_per_rev=steps_per_rev, microsteps=microsteps, pull_out_Nm=pull_out_Nm,
                    no_load_rpm=no_load_rpm, load=load) as sim:
        def check():
            if not sim.alive:
                raise RuntimeError("the simavr harness exited")

        return _serve_until_signal(sim.port, tcp, 250000, out, check)
