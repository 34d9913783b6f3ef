"""Launch the simavr harness running the real stepper firmware, on a pty.

``StepperSim`` builds (with make) and starts the harness ``simavr/build/stepper_sim`` beside
this module with ``mechhw/firmware/build/stepper.elf`` (both built into
``~/.cache/mechhw/`` instead when the package directory is read-only), reads the pty path from its first stdout line
and talks to its control channel (stdin/stdout JSON lines): pin-level stats of the
simulated STEP/DIR/EN pins, a measurement window, and an AVR reset.

With a :class:`CrankModel` (an MJCF file and its crank hinge) the harness co-simulates the
crank in MuJoCo (``simavr/crank_world.c``): in simulated AVR time, every world tick (0.25 ms or less),
the hybrid stepper's torque ``-T(w) sin(p (theta_rotor - theta_cmd))`` (p = steps_per_rev / 4)
from the pin-level step count drives the crank joint; missed steps come from the physics and
the index sensor reads the MuJoCo crank. Non-circular gear pairs (the export's
``mechhw_profile_*`` entries) follow their profiles, re-linearized every tick as ``world.World``
does (stats ``noncircular``). The harness links the MuJoCo C library of the
``mujoco`` pip wheel (extra ``sim``); without it only the ideal, unloaded crank is built.

The harness paces AVR time to the wall clock, so it needs a steady share of a core (about
15 % of one); beside CPU-bound processes at normal priority it is starved and AVR time falls
behind wall time. ``StepperSim`` therefore asks for SCHED_RR at a small priority
(``rt_priority``) and, where the OS refuses that, for a lower nice value (``nice``); where both
are refused it runs as started. Stats ``sched`` says which it got; ``lag_total_s``,
``lag_max_s`` and ``lag_events`` how much wall time it fell behind all the same.

Needs avr-gcc/avr-libc (firmware) and libsimavr-dev/libelf-dev (harness).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import shutil
import subprocess
import threading
from pathlib import Path

from mechhw.errors import DeviceError

PACKAGE = Path(__file__).resolve().parents[2]  # mechhw/
FIRMWARE_DIR = PACKAGE / "firmware"
HARNESS_DIR = Path(__file__).resolve().parent / "simavr"


def _build_dir(src: Path, name: str) -> Path:
    """``src/build`` in a writable checkout, else a per-user cache directory."""
    if os.access(src, os.W_OK):
        return src / "build"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mechhw" / name


FIRMWARE_BUILD = _build_dir(FIRMWARE_DIR, "firmware")
HARNESS_BUILD = _build_dir(HARNESS_DIR, "simavr")
FIRMWARE_ELF = FIRMWARE_BUILD / "stepper.elf"
HARNESS_BIN = HARNESS_BUILD / "stepper_sim"

_build_lock = threading.Lock()


def toolchain_missing() -> str | None:
    """Why the simulator cannot be built here, or None when it can."""
    if not shutil.which("avr-gcc"):
        return "avr-gcc not found (apt-get install gcc-avr avr-libc)"
    if not shutil.which("make"):
        return "make not found"
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        return "simavr headers not found (apt-get install libsimavr-dev libelf-dev)"
    if not Path("/usr/include/avr/io.h").exists() and not Path("/usr/lib/avr/include/avr/io.h").exists():
        return "avr-libc not found (apt-get install avr-libc)"
    return None


def mujoco_dir() -> Path | None:
    """The installed ``mujoco`` wheel's directory when it ships the C headers and library."""
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        return None
    d = Path(list(spec.submodule_search_locations)[0])
    if (d / "include" / "mujoco" / "mujoco.h").exists() and any(d.glob("libmujoco.so*")):
        return d
    return None


def build(force: bool = False) -> tuple[Path, Path]:
    """Run make for the firmware and the harness (with MuJoCo when installed); returns
    (elf, harness binary)."""
    why = toolchain_missing()
    if why:
        raise DeviceError("stepper-sim", f"cannot build the simulator: {why}")
    mj = mujoco_dir()
    with _build_lock:
        for d, out in ((FIRMWARE_DIR, FIRMWARE_BUILD), (HARNESS_DIR, HARNESS_BUILD)):
            args = ["make", "-s", "-C", str(d), f"BUILD={out}", f"FIRMWARE_DIR={FIRMWARE_DIR}"] + (["-B"] if force else [])
            if d == HARNESS_DIR:
                args.append(f"MUJOCO_DIR={mj or ''}")
            r = subprocess.run(args, capture_output=True, text=True)
            if r.returncode != 0:
                raise DeviceError("stepper-sim", f"make -C {d} failed:\n{r.stdout}{r.stderr}")
    return FIRMWARE_ELF, HARNESS_BIN


@dataclasses.dataclass(frozen=True)
class CrankModel:
    """The crank a simulated stepper turns: an MJCF file (``mechhw export mjcf``), its crank
    hinge (angle 0 at design phase 0), and optionally the initial ``qpos`` (nq,) with the
    loops closed at the starting crank angle (else the reference pose, crank set)."""

    mjcf: str
    joint: str
    qpos: tuple[float, ...] | None = None


@dataclasses.dataclass(frozen=True)
class StepperMotor:
    """The hybrid stepper turning a CrankModel, at the motor shaft, SI: holding torque
    ``pull_out_Nm`` at standstill falling linearly to 0 at ``no_load_rpm`` (0 = flat), rotor
    inertia (kg m^2), rotor viscous friction (always) and electrical damping against the
    field's turning (while enabled), N m s/rad; ``world_dt_s`` the co-simulation tick (0: the
    harness picks 0.25 / w_n of the motor's spring on the crank, within 2e-5 .. 2.5e-4 s)."""

    pull_out_Nm: float
    no_load_rpm: float = 0.0
    rotor_inertia_kgm2: float = 5.4e-6  # NEMA 17, 48 mm
    damping_Nms: float = 2e-4
    field_damping_Nms: float = 0.02
    world_dt_s: float = 0.0

    def args(self) -> list[str]:
        return ["--pull-out", repr(float(self.pull_out_Nm)), "--no-load-rpm", repr(float(self.no_load_rpm)),
                "--rotor-inertia", repr(float(self.rotor_inertia_kgm2)), "--damping", repr(float(self.damping_Nms)),
                "--field-damping", repr(float(self.field_damping_Nms)), "--world-dt", repr(float(self.world_dt_s))]


class StepperSim:
    """One running harness. Context manager; ``stop()`` is idempotent.

    Parameters mirror the harness options: ``steps_per_rev``, ``microsteps``,
    ``ratio`` (motor rev per crank rev), ``direction``, ``index_width`` and ``crank_start`` (crank
    rev), ``speed`` (simulated s per wall s; 0 = unthrottled). ``rt_priority``: SCHED_RR priority
    (1..99) to ask for when paced (0: never), ``nice``: the nice value to ask for when that is
    refused (0: none); stats ``sched`` (``"rr"``, ``"nice"`` or ``"normal"``) says which was
    granted. ``catch_up_s``: a lag behind wall time up to this is caught up, a longer one is
    given up (stats ``lag_*``). ``crank`` (a CrankModel) with
    ``motor`` (a StepperMotor): the motor turns that MuJoCo crank (stats ``world``,
    ``crank_rev`` from MuJoCo, ``slip`` commanded minus rotor microsteps, ``slip_periods``);
    without them the crank follows every enabled step exactly.
    """

    def __init__(self, steps_per_rev: int = 200, microsteps: int = 16, ratio: float = 1.0, direction: int = 1,
                 index_width: float = 0.005, crank_start: float = 0.25, speed: float = 1.0,
                 elf: Path | None = None, stderr=None, crank: CrankModel | None = None,
                 motor: StepperMotor | None = None, rt_priority: int = 5, nice: int = -10,
                 catch_up_s: float = 0.05):
        if not 0 <= int(rt_priority) <= 99:
            raise DeviceError("stepper-sim", f"rt_priority must be 0..99, got {rt_priority}")
        self.options = dict(steps_per_rev=steps_per_rev, microsteps=microsteps, ratio=ratio, direction=direction,
                            index_width=index_width, crank_start=crank_start, speed=speed,
                            rt_priority=int(rt_priority), nice=int(nice), catch_up_s=float(catch_up_s))
        if crank is not None and (motor is None or not motor.pull_out_Nm > 0):
            raise DeviceError("stepper-sim", "turning a MuJoCo crank needs the motor's pull-out torque > 0 "
                                             "([sim] pull_out_torque_Nm)")
        if crank is not None and mujoco_dir() is None:
            raise DeviceError("stepper-sim", "turning a MuJoCo crank needs the mujoco package: pip install 'mechhw[sim]'")
        self.crank, self.motor = crank, motor
        self._elf = elf
        self._stderr = stderr
        self._proc: subprocess.Popen | None = None
        self._lock = threading.Lock()
        self.port: str = ""
        self.final_stats: dict | None = None

    def start(self) -> "StepperSim":
        elf, harness = build()
        elf = self._elf or elf
        o = self.options
        args = [str(harness), "--steps-per-rev", str(o["steps_per_rev"]), "--microsteps", str(o["microsteps"]),
                "--ratio", repr(float(o["ratio"])), "--direction", str(int(o["direction"])),
                "--index-width", repr(float(o["index_width"])),
                "--crank-start", repr(float(o["crank_start"])), "--speed", repr(float(o["speed"])),
                "--rt-priority", str(o["rt_priority"]), "--nice", str(o["nice"]),
                "--catch-up", repr(o["catch_up_s"])]
        if self.crank is not None:
            args += ["--mjcf", str(self.crank.mjcf), "--joint", self.crank.joint] + self.motor.args()
            if self.crank.qpos is not None:
                args += ["--qpos", ",".join(repr(float(x)) for x in self.crank.qpos)]
        args.append(str(elf))
        err = self._stderr if self._stderr is not None else subprocess.DEVNULL
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err,
                                      text=True, bufsize=1)
        line = self._proc.stdout.readline()
        if not line.startswith("port: "):
            self.stop()
            why = " (it refused its options: set MECHHW_SIM_STDERR=1 to see why)" if self._proc.returncode == 2 else ""
            raise DeviceError("stepper-sim", f"harness did not report its pty (got {line!r}){why}")
        self.port = line.split(":", 1)[1].strip()
        return self

    def __enter__(self):
        return self.start() if self._proc is None else self

    def __exit__(self, *exc):
        self.stop()
        return False

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    def _command(self, cmd: str) -> dict:
        with self._lock:
            if not self.alive:
                raise DeviceError("stepper-sim", "harness is not running")
            self._proc.stdin.write(cmd + "\n")
            self._proc.stdin.flush()
            line = self._proc.stdout.readline()
        if not line:
            raise DeviceError("stepper-sim", "harness closed its control channel")
        return json.loads(line)

    def stats(self) -> dict:
        """Pin-level counters: steps, position (microsteps), cycle times, EN state, ...; the
        scheduling granted (``sched``) and the wall time lost behind the clock (``lag_*``)."""
        return self._command("stats")

    def mark(self) -> dict:
        """Restart the measurement window (``w_*`` fields of stats)."""
        return self._command("mark")

    def reset(self) -> dict:
        """Reset the simulated AVR (as the reset pin would): the firmware reboots."""
        return self._command("reset")

    def kill(self) -> None:
        """Kill the harness abruptly (the pty vanishes), for port-loss tests."""
        if self.alive:
            self._proc.kill()
            self._proc.wait(timeout=5)

    def stop(self) -> None:
        p = self._proc
        if p is None:
            return
        if p.poll() is None:
            try:
                with self._lock:
                    p.stdin.write("quit\n")
                    p.stdin.flush()
                    out = p.stdout.read()
                for line in out.splitlines():
                    if line.startswith("{"):
                        self.final_stats = json.loads(line)
                p.wait(timeout=5)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                p.kill()
                p.wait(timeout=5)
        for f in (p.stdin, p.stdout):
            try:
                if f:
                    f.close()
            except OSError:
                pass


def motor_for_config(config, options) -> StepperMotor | None:
    """The StepperMotor of a device file: ``[sim] pull_out_torque_Nm`` and ``options.no_load_rpm``
    (None without a pull-out torque)."""
    t = config.sim.get("pull_out_torque_Nm", 0.0)
    return StepperMotor(float(t), float(options.no_load_rpm or 0.0)) if t > 0 else None


def sim_for_config(config, options, crank: CrankModel | None = None) -> StepperSim:
    """A harness whose motor model matches a stepper DeviceConfig and its StepperOptions;
    ``crank``: the MuJoCo crank it turns (needs ``[sim] pull_out_torque_Nm``)."""
    o = options
    return StepperSim(steps_per_rev=o.steps_per_rev, microsteps=o.microsteps, ratio=float(config.ratio),
                      direction=int(config.direction), crank_start=o.sim_crank_start, index_width=o.sim_index_width,
                      stderr=None if os.environ.get("MECHHW_SIM_STDERR") else subprocess.DEVNULL,
                      crank=crank, motor=motor_for_config(config, o) if crank is not None else None)
