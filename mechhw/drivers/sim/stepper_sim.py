"""Launch the simavr harness running the real stepper firmware, on a pty.

``StepperSim`` builds (with make) and starts the harness ``simavr/build/stepper_sim`` beside
this module with ``mechhw/firmware/build/stepper.elf`` (both built into
``~/.cache/mechhw/`` instead when the package directory is read-only), reads the pty path from its first stdout line
and talks to its control channel (stdin/stdout JSON lines): pin-level stats of the
simulated STEP/DIR/EN pins, a measurement window, and an AVR reset.

Needs avr-gcc/avr-libc (firmware) and libsimavr-dev/libelf-dev (harness).
"""

from __future__ import annotations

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


def build(force: bool = False) -> tuple[Path, Path]:
    """Run make for the firmware and the harness; returns (elf, harness binary)."""
    why = toolchain_missing()
    if why:
        raise DeviceError("stepper-sim", f"cannot build the simulator: {why}")
    with _build_lock:
        for d, out in ((FIRMWARE_DIR, FIRMWARE_BUILD), (HARNESS_DIR, HARNESS_BUILD)):
            args = ["make", "-s", "-C", str(d), f"BUILD={out}", f"FIRMWARE_DIR={FIRMWARE_DIR}"] + (["-B"] if force else [])
            r = subprocess.run(args, capture_output=True, text=True)
            if r.returncode != 0:
                raise DeviceError("stepper-sim", f"make -C {d} failed:\n{r.stdout}{r.stderr}")
    return FIRMWARE_ELF, HARNESS_BIN


class StepperSim:
    """One running harness. Context manager; ``stop()`` is idempotent.

    Parameters mirror the harness options: ``steps_per_rev``, ``microsteps``,
    ``ratio`` (motor rev per crank rev), ``direction``, ``index_width`` and ``crank_start`` (crank
    rev), ``speed`` (simulated s per wall s; 0 = unthrottled). ``pull_out_Nm`` (motor, N m at
    standstill, falling linearly to 0 at ``no_load_rpm``) with ``load`` (a crank load table:
    torque (N,) N m and c2 (N,) N m s^2 at crank phases k/N; the load is torque + c2 w^2):
    steps the load does not let through are missed (the crank stays; stats "slip").
    """

    def __init__(self, steps_per_rev: int = 200, microsteps: int = 16, ratio: float = 1.0, direction: int = 1,
                 index_width: float = 0.005, crank_start: float = 0.25, speed: float = 1.0,
                 elf: Path | None = None, stderr=None, pull_out_Nm: float = 0.0, no_load_rpm: float = 0.0,
                 load=None):
        self.options = dict(steps_per_rev=steps_per_rev, microsteps=microsteps, ratio=ratio, direction=direction,
                            index_width=index_width, crank_start=crank_start, speed=speed)
        self.pull_out = (float(pull_out_Nm), float(no_load_rpm))
        self.load = load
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
                "--crank-start", repr(float(o["crank_start"])), "--speed", repr(float(o["speed"]))]
        if self.pull_out[0] > 0 and self.load is not None:
            tq, c2 = self.load
            table = ",".join(f"{a:.9g},{b:.9g}" for a, b in zip(tq, c2))
            args += ["--pull-out", repr(self.pull_out[0]), "--no-load-rpm", repr(self.pull_out[1]), "--load", table]
        args.append(str(elf))
        err = self._stderr if self._stderr is not None else subprocess.DEVNULL
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err,
                                      text=True, bufsize=1)
        line = self._proc.stdout.readline()
        if not line.startswith("port: "):
            self.stop()
            raise DeviceError("stepper-sim", f"harness did not report its pty (got {line!r})")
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
        """Pin-level counters: steps, position (microsteps), cycle times, EN state, ..."""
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


def sim_for_config(config, options, load=None) -> StepperSim:
    """A harness whose motor model matches a stepper DeviceConfig and its StepperOptions;
    ``load``: the crank load table (see StepperSim), used with ``[sim] pull_out_torque_Nm``."""
    o = options
    return StepperSim(steps_per_rev=o.steps_per_rev, microsteps=o.microsteps, ratio=float(config.ratio),
                      direction=int(config.direction), crank_start=o.sim_crank_start, index_width=o.sim_index_width,
                      stderr=None if os.environ.get("MECHHW_SIM_STDERR") else subprocess.DEVNULL,
                      pull_out_Nm=config.sim.get("pull_out_torque_Nm", 0.0), no_load_rpm=o.no_load_rpm or 0.0,
                      load=load)
