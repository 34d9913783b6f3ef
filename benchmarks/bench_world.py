"""Co-simulation speed of the MuJoCo world, against the built-in load plant in the same run.

For each design the exported MJCF is stepped as the simulated servo steps its plant: 2 kHz
(dt = 0.5 ms, one MuJoCo step each), a motor torque with electrical damping on the crank,
for ``--seconds`` of simulated time. The figure is simulated seconds per wall second (must
be >= 2 to drive a device in real time with margin). Baseline: ``plant.LoadCrank``, the
built-in plant (the design's predicted load as a table), stepped the same way. Also: the
loop closure error at the end, and the wall time of one ``required_torque`` cycle (360
phases). Writes the section "## MuJoCo world (co-simulation)" of benchmarks/RESULTS.md.

Run: python benchmarks/bench_world.py [--seconds S]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mechhw.design.solver import simulate  # noqa: E402
from mechhw.drivers.sim.plant import LoadCrank  # noqa: E402
from mechhw.drivers.sim.world import World  # noqa: E402
from mechhw.files.assembly import load_assembly  # noqa: E402
from mechhw.files.mjcf import assembly_to_mjcf  # noqa: E402
from mechhw.jobs.drive import design_load  # noqa: E402
from results import machine, write_section  # noqa: E402

SECTION = "## MuJoCo world (co-simulation)"
DESIGNS = ["configs/examples/fourbar.toml", "configs/examples/geared_fivebar.toml", "configs/examples/jansen.toml"]
DT = 5e-4  # the simulated servo's physics sub-step


def run(plant, seconds: float) -> float:
    """Wall seconds to step ``plant`` through ``seconds`` at DT under a servo-like torque."""
    plant.attach(1e-3, 0.0, 0.0)
    n = int(round(seconds / DT))
    t = time.perf_counter()
    for _ in range(n):
        plant.step(DT, 0.5 - 0.1 * plant.w, 0.1, 0.0)  # ~ a velocity loop near 5 rad/s
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per design (default 2)")
    a = ap.parse_args()
    rows = []
    for d in DESIGNS:
        asm = load_assembly(ROOT / d)
        ex = assembly_to_mjcf(asm)
        world = World(ex.xml, ex.crank_joint)
        w_wall = run(world, a.seconds)
        loop = world.loop_error()
        turns = world.phase
        base = LoadCrank(design_load(simulate(asm, steps=360)))
        b_wall = run(base, a.seconds)
        t = time.perf_counter()
        World(ex.xml, ex.crank_joint).required_torque(30.0, 360)
        inv = time.perf_counter() - t
        rows.append((asm.name, world.model.nv, a.seconds / w_wall, a.seconds / b_wall, loop, turns, inv))
        print(f"{asm.name}: MuJoCo {a.seconds / w_wall:.1f}x real time, built-in {a.seconds / b_wall:.0f}x; "
              f"loop {loop * 1e6:.3g} um after {turns:.2f} turns; required_torque {inv:.2f} s")
    lines = [f"Machine: {machine()}.", "",
             f"Plant stepped at {1 / DT:g} Hz (one MuJoCo step per servo sub-step) for {a.seconds:g} s simulated "
             "under a servo-like torque; speed = simulated s per wall s (>= 2 needed). Baseline: the built-in "
             "`LoadCrank` plant with the design's predicted load, same steps, same run.", "",
             "| design | MuJoCo dofs | MuJoCo (sim s / wall s) | built-in LoadCrank | ratio "
             "| loop closure after the run | turns | required_torque, 360 phases |",
             "|---|---|---|---|---|---|---|---|"]
    for name, nv, w, b, loop, turns, inv in rows:
        lines.append(f"| {name} | {nv} | {w:.1f}x | {b:.0f}x | {b / w:.0f}x slower | {loop * 1e6:.3g} um | "
                     f"{turns:.2f} | {inv:.2f} s |")
    ok = all(r[2] >= 2 for r in rows)
    lines += ["", f"Real-time requirement (>= 2x): {'met' if ok else 'NOT met'} for every design."]
    write_section(SECTION, "\n".join(lines))
    if not ok:
        sys.exit(1)


if __name__ == "__main__":
    main()
