"""`mechhw sim dxl` / `mechhw sim stepper`: a simulated device on a pty, turning a crank from a file.

The load file (``--load``) is turned into a crank plant here and handed to the simulator,
which never reads design files itself: a design TOML becomes its MuJoCo model
(``export.world_for_design``; never the design's own prediction); a torque CSV
``phase,torque_Nm`` becomes a ``load(phase_rev, speed_rps)`` callable. The simulated
stepper turns a design only as its MuJoCo model, an MJCF file the harness reads
(``stepper_crank``).
"""

from __future__ import annotations

__all__ = ["serve_dxl", "serve_dxl_tcp", "serve_stepper", "stepper_crank"]


def serve_dxl(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load_path: str | None = None,
              ratio: float = 1.0, out=print) -> int:
    """Serve until SIGINT/SIGTERM; the first line printed is ``port: /dev/pts/N``."""
    from mechhw.drivers.sim import dxl_server
    from mechhw.jobs.drive import sim_load

    load = sim_load(load_path, "--load") if load_path else None  # a design: its MuJoCo world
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

    load = sim_load(load_path, "--load") if load_path else None  # a design: its MuJoCo world
    with dxl_server.start_sim(model, ids=tuple(ids), baud=baud, load=load, ratio=ratio) as srv:
        def check():
            if srv.error is not None:
                raise srv.error

        return _serve_until_signal(srv.port, tcp, baud, out, check)


def stepper_crank(design, crank_start: float = 0.25):
    """The design (a design file or an Assembly) exported to MuJoCo as the crank a simulated stepper turns.

    A context manager yielding a ``stepper_sim.CrankModel``: the MJCF in a temporary file
    (the harness reads it when it starts, so open the simulator inside the ``with``), its
    crank joint, and the pose with the loops closed at ``crank_start`` (crank rev; by
    ``World.place``, so non-circular pairs start on their profiles).
    """
    import contextlib
    import math
    import tempfile
    from pathlib import Path

    from mechhw.design.assembly import Assembly
    from mechhw.drivers.sim.stepper_sim import CrankModel
    from mechhw.drivers.sim.world import World
    from mechhw.errors import InputError
    from mechhw.files.assembly import load_assembly
    from mechhw.files.atomic import write_text
    from mechhw.files.mjcf import assembly_to_mjcf

    model = assembly_to_mjcf(design if isinstance(design, Assembly) else load_assembly(design))
    if abs(model.driver_ratio - 1.0) > 1e-12:
        raise InputError(str(design), "driver.ratio", "the simulated stepper turns the crank joint itself: "
                                                      f"needs driver ratio 1, got {model.driver_ratio:g}")
    world = World(model.xml, model.crank_joint)
    world.place(2.0 * math.pi * crank_start)
    qpos = tuple(float(x) for x in world.data.qpos)

    @contextlib.contextmanager
    def files():
        with tempfile.TemporaryDirectory(prefix="mechhw-stepper-") as tmp:
            path = Path(tmp) / "crank.xml"
            write_text(path, model.xml)
            yield CrankModel(str(path), model.crank_joint, qpos)

    return files()


def serve_stepper(load_path: str | None = None, pull_out_Nm: float = 0.0, no_load_rpm: float = 600.0,
                  steps_per_rev: int = 200, microsteps: int = 16, tcp: int | None = None, out=print) -> int:
    """Our stepper firmware under simavr on a pty until SIGINT/SIGTERM; first line ``port: /dev/pts/N``.

    ``load_path`` (a design TOML): the motor (``pull_out_Nm`` N m at standstill, linear to 0
    at ``no_load_rpm``) turns the design's MuJoCo model (``stepper_crank``); steps it cannot
    follow are missed. Without it the crank follows every step.
    """
    import contextlib

    from mechhw.drivers.sim.stepper_sim import StepperMotor, StepperSim
    from mechhw.errors import InputError

    if pull_out_Nm < 0:
        raise InputError("--pull-out", "", f"must be >= 0 N m, got {pull_out_Nm}")
    if no_load_rpm < 0:
        raise InputError("--no-load-rpm", "", f"must be >= 0 rpm, got {no_load_rpm}")
    crank = contextlib.nullcontext(None)
    if load_path:
        if not str(load_path).lower().endswith(".toml"):
            raise InputError("--load", "load", f"{load_path}: expected a design .toml")
        if not pull_out_Nm > 0:
            raise InputError("--pull-out", "", "turning a design's MuJoCo model needs the motor's pull-out torque > 0")
        crank = stepper_crank(load_path)
    motor = StepperMotor(pull_out_Nm, no_load_rpm) if pull_out_Nm > 0 else None
    with crank as model, StepperSim(steps_per_rev=steps_per_rev, microsteps=microsteps, crank=model,
                                    motor=motor if model is not None else None) as sim:
        def check():
            if not sim.alive:
                raise RuntimeError("the simavr harness exited")

        return _serve_until_signal(sim.port, tcp, 250000, out, check)
