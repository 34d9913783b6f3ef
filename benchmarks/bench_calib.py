"""Co-simulation speed of the simulated servo turning the MuJoCo world, and calibration wall time.

1. Co-simulation: a simulated XM430 (``ServoSim``: velocity loop, motor, friction) in
   velocity mode at 30 rpm turns a design's MuJoCo world (``World``, with backlash), stepped
   in simulated time with no bus; figure: simulated seconds per wall second (must be >= 2
   to serve a real-time bus with margin). Baseline in the same run: the same servo turning
   ``LoadCrank`` with the design's predicted load.
2. Calibration: ``mechhw calib`` on the simulated servo (``port = "sim"``, the driver's bus
   answered in-process) against the weighted crank with injected imperfections, once on the
   wall clock (the baseline: real time) and once on a ``VirtualClock`` (simulated time, as
   the tests run it), one right after the other; wall and CPU time of each, their ratio, and
   the figures each recovered.

Writes the section "## Calibration (co-simulated servo)" of benchmarks/RESULTS.md.
Run: python benchmarks/bench_calib.py [--seconds S] [--no-calib]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mechhw.design.solver import simulate  # noqa: E402
from mechhw.drivers.dynamixel import table as T  # noqa: E402
from mechhw.drivers.sim.servo import ServoSim  # noqa: E402
from mechhw.files.assembly import load_assembly  # noqa: E402
from mechhw.jobs.drive import design_load  # noqa: E402
from mechhw.jobs.export import world_for_design  # noqa: E402
from results import machine, write_section  # noqa: E402

SECTION = "## Calibration (co-simulated servo)"
DESIGNS = ["tests/data/weighted_crank.toml", "tests/calib/data/heavy_fourbar.toml", "configs/examples/jansen.toml"]


def servo_speed(plant, seconds: float) -> float:
    """Simulated s per wall s of a servo in velocity mode at 30 rpm turning ``plant``."""
    s = ServoSim("XM430-W350", plant=plant)
    s.set("Operating Mode", T.MODE_VELOCITY)
    s.set("Torque Enable", 1)
    s.set("Goal Velocity", int(round(30.0 / s.model.velocity_unit_rpm)))
    t0 = time.perf_counter()
    s.advance(seconds)
    wall = time.perf_counter() - t0
    return seconds / wall


def calib_runs() -> tuple[float, list[tuple[str, float, float, object]]]:
    """Simulated seconds of the runs, and (clock, wall s, CPU s, Calibration) per clock."""
    from mechhw.drivers.base import VirtualClock, WallClock
    from mechhw.jobs.calib import calibrate

    rpms = (12.0, 24.0, 36.0)
    sim_s = sum(2 * (1.25 / (r / 60.0) + r / 60.0 / 2.0) for r in rpms)  # cruise + ramps at 2 rev/s^2
    out = []
    with tempfile.TemporaryDirectory() as d:
        dev = Path(d) / "dev.toml"
        dev.write_text((ROOT / "configs/devices/sim-xm430.toml").read_text()
                       + "\n[sim]\nzero_offset_deg = 7.5\nbacklash_deg = 1.0\n")
        for name, clock in (("wall clock", WallClock()), ("VirtualClock", VirtualClock())):
            t0, c0 = time.perf_counter(), time.process_time()
            cal = calibrate(dev, ROOT / "tests/data/weighted_crank.toml", None, rpms, clock=clock)
            out.append((name, time.perf_counter() - t0, time.process_time() - c0, cal))
    return sim_s, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated seconds per co-simulation run")
    ap.add_argument("--no-calib", action="store_true")
    a = ap.parse_args()
    rows = ["| design | servo + MuJoCo world (sim s / wall s) | servo + LoadCrank baseline | ratio |", "|---|---|---|---|"]
    for path in DESIGNS:
        world = world_for_design(ROOT / path, {"backlash_deg": 0.5})
        base = design_load(simulate(load_assembly(ROOT / path), steps=360))
        w = servo_speed(world, a.seconds)
        b = servo_speed(base, a.seconds)
        rows.append(f"| {Path(path).stem} | {w:.1f}x | {b:.1f}x | {b / w:.1f} |")
        print(rows[-1], flush=True)
    text = ("Servo physics at 2 kHz (0.5 ms sub-steps) in velocity mode at 30 rpm, "
            f"{a.seconds:g} simulated s per run, no bus. Needs >= 2x real time.\n\n" + "\n".join(rows) + "\n")
    if not a.no_calib:
        sim_s, runs = calib_runs()
        load = os.getloadavg()[0]
        text += (f"\n`mechhw calib` on the simulated XM430 (weighted crank with 7.5 deg zero offset and 1.0 deg "
                 f"backlash injected, 12/24/36 rpm both ways: {sim_s:.1f} s of runs), wall clock then VirtualClock, "
                 f"back to back, load average {load:.1f}:\n\n"
                 "| clock | wall s | CPU s | wall / wall-clock run | zero offset deg | backlash deg | Kt N m/A |\n"
                 "|---|---|---|---|---|---|---|\n")
        base = runs[0][1]
        for name, wall, cpu, cal in runs:
            text += (f"| {name} | {wall:.1f} | {cpu:.1f} | {wall / base:.2f} | {cal.zero_offset_deg:.3f} | "
                     f"{cal.backlash_deg:.3f} | {cal.torque_constant_Nm_per_A:.4f} |\n")
        print(text)
    write_section(SECTION, f"{machine()}, load average {os.getloadavg()[0]:.1f} at the end\n\n" + text)


if __name__ == "__main__":
    main()
