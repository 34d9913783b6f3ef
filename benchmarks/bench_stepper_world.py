"""Co-simulation speed of the simulated stepper turning a design's MuJoCo model.

The harness (our firmware under simavr, ``mechhw/drivers/sim/simavr``) runs unthrottled
(``speed = 0``) while the firmware homes (steps at 30 crank rpm, driver enabled), and the
figure is simulated seconds per wall second over ``--seconds`` of wall time, with the motor of
``configs/devices/sim-stepper.toml`` (0.35 N m, 600 rpm no-load): >= 2 is needed
to run a device in real time with margin. With a design the motor's torque drives its MuJoCo
crank every world tick of simulated time (one mj_step each; 4 kHz for these designs, the
``world_dt_s`` column); the baseline, in the same
run, is the same harness with the ideal crank (no world). Designs: the weighted crank, the
four-bar, the geared five-bar and the Jansen leg. Writes the section "## Stepper on the MuJoCo
world (simavr co-simulation)" of benchmarks/RESULTS.md.

Run: python benchmarks/bench_stepper_world.py [--seconds S]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mechhw.drivers.sim.stepper_sim import StepperMotor, StepperSim, build, toolchain_missing  # noqa: E402
from mechhw.firmware import protocol as P  # noqa: E402
from mechhw.jobs.sim import stepper_crank  # noqa: E402
from results import machine, write_section  # noqa: E402
from tests.fakes.stepper_fixtures import RawClient  # noqa: E402

SECTION = "## Stepper on the MuJoCo world (simavr co-simulation)"
DESIGNS = ["tests/data/weighted_crank.toml", "configs/examples/fourbar.toml", "configs/examples/geared_fivebar.toml",
           "configs/examples/jansen.toml"]


def rate(crank, seconds: float) -> tuple[float, float]:
    """Simulated s per wall s of an unthrottled harness homing at 30 rpm (``crank`` or ideal),
    and its world tick (s, 0 without a world)."""
    motor = StepperMotor(0.35, 600.0) if crank is not None else None  # configs/devices/sim-stepper.toml's
    with StepperSim(speed=0.0, crank=crank, motor=motor) as sim:
        c = RawClient(sim.port)
        try:
            c.ok(P.req_connect(0x42))
            c.ok(P.req_set_watchdog(P.WATCHDOG_MAX_MS))
            c.ok(P.req_enable(True))
            interval = int(round(P.TICK_HZ / (0.5 * 3200)))  # 30 rpm
            c.ok(P.req_home(P.DIR_POSITIVE, interval, 10 ** 6))
            s0, t0 = sim.stats()["sim_s"], time.perf_counter()
            time.sleep(seconds)
            st, t1 = sim.stats(), time.perf_counter()
        finally:
            c.close()
    return (st["sim_s"] - s0) / (t1 - t0), st.get("world_dt_s", 0.0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0, help="wall seconds per measurement (default 3)")
    a = ap.parse_args()
    why = toolchain_missing()
    if why:
        raise SystemExit(f"cannot build the simulator: {why}")
    build()
    rows = []
    for d in DESIGNS:
        base, _ = rate(None, a.seconds)
        with stepper_crank(ROOT / d) as crank:
            world, dt = rate(crank, a.seconds)
        rows.append((d, world, base, dt))
        print(f"{d}: {world:.2f} x real time with MuJoCo (tick {dt * 1e6:.0f} us), {base:.2f} x ideal crank",
              flush=True)
    load = os.getloadavg()[0]
    lines = [__doc__.split("\n\n")[1].split(" Writes the section")[0].replace("\n", " "), "",
             f"Machine: {machine()}; load average {load:.1f} at the end (other work shared the CPUs).", "",
             "| design | world_dt_s [us] | with the MuJoCo crank [sim s / wall s] | ideal crank, same run | ratio |",
             "|---|---|---|---|---|"]
    lines += [f"| {Path(d).stem} | {dt * 1e6:.0f} | {w:.2f} | {b:.2f} | {w / b:.2f} |" for d, w, b, dt in rows]
    write_section(SECTION, "\n".join(lines))


if __name__ == "__main__":
    main()
