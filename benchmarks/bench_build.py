"""`mechhw build` end to end (paper Sec. 6.2-6.4): a design file to every printable file.

Builds DESIGN_OR_CHARACTER (default: the largest bundled character, configs/characters/ema_walk.toml,
designed end to end with its file's time budget) with the exact intersection check at all 72
phases, and times each stage. Baseline in the same run: simulating the same design over the
360 phases the build uses (``solver.simulate``), so the ratio says how much the build costs
beyond the kinematics it starts from. Peak memory: the process's peak resident set (manifold's
and shapely's C++ heaps included), and the load average at the start and end of the build. Writes the ``## Build`` section of benchmarks/RESULTS.md.

    python benchmarks/bench_build.py [DESIGN_OR_CHARACTER] [--check-phases N]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import best_of, machine, write_section  # noqa: E402

HEADING = "## Build"
ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("design", nargs="?", default=str(ROOT / "configs" / "characters" / "ema_walk.toml"))
    ap.add_argument("--check-phases", type=int, default=72)
    args = ap.parse_args()
    from mechhw.design.solver import simulate
    from mechhw.files.assembly import load_assembly
    from mechhw.jobs.build import STEPS, build_file, grounded_to_shafts

    path = Path(args.design)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = build_file(path, Path(tmp) / "out", check_steps=args.check_phases, progress=None)
        total = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux -> MiB
    asm = grounded_to_shafts(load_assembly(path)) if path.suffix == ".toml" and "actuations" not in path.read_text() \
        else res.assembly
    base = best_of(lambda: simulate(asm, steps=STEPS), repeat=3)
    sp = res.supports
    stages = " | ".join(f"{k} {v:.2f}" for k, v in res.seconds.items() if k != "total")
    name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    text = f"""{HEADING}

{machine()}, load average {load0:.1f} at the start and {load1:.1f} at the end of the build. `python benchmarks/bench_build.py {name} --check-phases {args.check_phases}`:
{res.stats['components']} components, {len(res.parts.parts)} parts on {res.layering.count} layers.

| | s |
|---|---:|
| `mechhw build` (everything, exact check at {res.checked_phases} phases) | {total:.2f} |
| baseline: simulate the design at {STEPS} phases | {base:.3f} |
| ratio | {total / base:.0f}x |

Stages (s): {stages}. Peak resident memory of the process: {rss:.0f} MiB. Budget: 2 min.
Supports: walls in slots {sp.walls} ({sum(0 < k < res.layering.count for k in sp.walls)} between layers),
{len(sp.supported)} shafts held, {len(sp.unsupported)} unsupported{': ' + ', '.join(sp.unsupported) if sp.unsupported else ''}.
"""
    write_section(HEADING, text)
    print(text)


if __name__ == "__main__":
    main()
