"""Co-simulation speed of the MuJoCo world, against the built-in load plant in the same run.

For each design the exported MJCF is stepped as the simulated servo steps its plant: 2 kHz
(dt = 0.5 ms, one MuJoCo step each), a motor torque with electrical damping on the crank,
for ``--seconds`` of simulated time. The figure is simulated seconds per wall second (must
be >= 2 to drive a device in real time with margin). Baseline: ``plant.LoadCrank``, the
built-in plant (the design's predicted load as a table), stepped the same way. Also: the
loop closure error at the end, the wall time of one ``required_torque`` cycle (360
phases) and its largest deviation from mechhw's virtual-work torque over that cycle.
Designs: the four-bar, geared five-bar and Jansen leg examples, and the bundled characters
froggy, pushing_man and ema_walk designed here (``mechhw design``, gear trains to one input). Writes
the section "## MuJoCo world (co-simulation)" of benchmarks/RESULTS.md.

Run: python benchmarks/bench_world.py [--seconds S] [--no-characters]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from mechhw.design.dynamics import driver_torque  # noqa: E402
from mechhw.design.solver import cycle_phases, simulate  # noqa: E402
from mechhw.drivers.sim.plant import LoadCrank  # noqa: E402
from mechhw.drivers.sim.world import World  # noqa: E402
from mechhw.files.assembly import load_assembly  # noqa: E402
from mechhw.files.mjcf import assembly_to_mjcf  # noqa: E402
from mechhw.jobs.drive import design_load  # noqa: E402
from results import machine, write_section  # noqa: E402

SECTION = "## MuJoCo world (co-simulation)"
DESIGNS = ["configs/examples/fourbar.toml", "configs/examples/geared_fivebar.toml", "configs/examples/jansen.toml"]
CHARACTERS = ["froggy", "pushing_man", "ema_walk"]  # configs/characters/NAME.toml, designed here
RPM = 30.0  # required_torque and the agreement check
DT = 5e-4  # the simulated servo's physics sub-step


def run(plant, seconds: float) -> float:
    """Wall seconds to step ``plant`` through ``seconds`` at DT under a servo-like torque."""
    plant.attach(1e-3, 0.0, 0.0)
    n = int(round(seconds / DT))
    t = time.perf_counter()
    for _ in range(n):
        plant.step(DT, 0.5 - 0.1 * plant.w, 0.1, 0.0)  # ~ a velocity loop near 5 rad/s
    return time.perf_counter() - t


def designed(tmp: Path) -> list[Path]:
    """Design files of the bundled CHARACTERS, designed into ``tmp``."""
    from mechhw.jobs.design import design_file

    out = []
    for name in CHARACTERS:
        design_file(ROOT / "configs" / "characters" / f"{name}.toml", tmp / name, progress=False)
        out.append(tmp / name / "design.toml")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per design (default 2)")
    ap.add_argument("--no-characters", action="store_true", help="only the example mechanisms")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        paths = [ROOT / d for d in DESIGNS] + ([] if a.no_characters else designed(Path(tmp)))
        for path in paths:
            asm = load_assembly(path)
            ex = assembly_to_mjcf(asm)
            world = World(ex.xml, ex.crank_joint)
            w_wall = run(world, a.seconds)
            loop, coup = world.closure_error()
            turns = world.phase
            traj = simulate(asm, steps=360)
            base = LoadCrank(design_load(traj))
            b_wall = run(base, a.seconds)
            t = time.perf_counter()
            r = ex.driver_ratio
            _, tau = World(ex.xml, ex.crank_joint).required_torque(RPM * r, phases=r * cycle_phases(360))
            inv = time.perf_counter() - t
            # agreement on every 5th phase: mechhw's torque costs a QR per phase (0.3 s on ema_walk)
            ours = driver_torque(simulate(asm, cycle_phases(360)[::5]), RPM)
            dev = float(np.max(np.abs(tau[::5] * np.sign(r) - ours)) / np.max(np.abs(ours)))
            rows.append((asm.name, world.model.nv, a.seconds / w_wall, a.seconds / b_wall, loop, coup, turns, inv,
                         dev))
            print(f"{asm.name}: MuJoCo {a.seconds / w_wall:.1f}x real time, built-in {a.seconds / b_wall:.0f}x; "
                  f"loops {loop * 1e6:.3g} um, couplings {coup * 1e6:.3g} urad after {turns:.2f} turns; "
                  f"required_torque {inv:.2f} s, {dev:.2g} of peak from virtual work")
    lines = [f"Machine: {machine()}.", "",
             f"Plant stepped at {1 / DT:g} Hz (one MuJoCo step per servo sub-step) for {a.seconds:g} s simulated "
             "under a servo-like torque; speed = simulated s per wall s (>= 2 needed). Baseline: the built-in "
             "`LoadCrank` plant with the design's predicted load, same steps, same run. froggy, pushing_man and "
             "ema_walk are the bundled characters designed by the benchmark (gear trains to one input; ema_walk's "
             "4 timing pairs are non-circular). Residuals: the largest loop (connect) and gear-coupling residuals "
             "at the end of the run. Agreement: "
             f"MuJoCo's `required_torque` at {RPM:g} rpm against mechhw's virtual-work torque, largest "
             "deviation over the peak, at 72 of the 360 phases.", "",
             "| design | MuJoCo dofs | MuJoCo (sim s / wall s) | built-in LoadCrank | ratio "
             "| loops after the run | gear couplings | turns | required_torque, 360 phases | agreement |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, nv, w, b, loop, coup, turns, inv, dev in rows:
        lines.append(f"| {name} | {nv} | {w:.1f}x | {b:.0f}x | {b / w:.1f}x slower | {loop * 1e6:.3g} um | "
                     f"{coup * 1e6:.3g} urad | {turns:.2f} | {inv:.2f} s | {dev:.2g} |")
    ok = all(r[2] >= 2 for r in rows)
    lines += ["", f"Real-time requirement (>= 2x): {'met' if ok else 'NOT met'} for every design."]
    write_section(SECTION, "\n".join(lines))
    if not ok:
        sys.exit(1)


if __name__ == "__main__":
    main()
