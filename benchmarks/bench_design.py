"""`mechhw design` of the largest bundled character (ema_walk: 5 mechanisms, 4 timing pairs) end to end.

The figure is the wall time of ``jobs.design.design_file`` (read, design every curve, gear train,
assemble, simulate 360 phases, write the four files) at the character's own synthesis budget.
Baseline, measured in the same run: the plain single-curve pipeline (``synthesis.synthesize``, the
`mechhw synthesize` step: query + optimize, same time budget per curve) run on each of the
character's attachment curves, summed. Their ratio is what the character adds: gear boxes,
the re-fit on the character part, the teeth snap and re-fit, the timing pairs, the gear train and
the checked simulation. CPU seconds are given too (the machine is shared).

Writes the ``## Character design`` section of benchmarks/RESULTS.md and prints it.

    python benchmarks/bench_design.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import machine, write_section  # noqa: E402

HEADING = "## Character design"
CHARACTER = ROOT / "configs" / "characters" / "ema_walk.toml"


def main() -> None:
    from mechhw.design.character import attach_curve, chains
    from mechhw.design.synthesis import synthesize
    from mechhw.files.character import load_character
    from mechhw.files.database import default_database
    from mechhw.jobs.design import design_file

    ch = load_character(CHARACTER)
    t = time.perf_counter()
    db = default_database()
    t_db = time.perf_counter() - t
    curves = [attach_curve(ch, k, c) for k, c in enumerate(chains(ch))]
    # baseline: the single-curve pipeline on each attachment curve, same budget
    w0, c0 = time.perf_counter(), time.process_time()
    for q in curves:
        synthesize(q, db, k=3, time_limit=ch.time_limit)
    base_wall, base_cpu = time.perf_counter() - w0, time.process_time() - c0
    with tempfile.TemporaryDirectory() as out:
        w0, c0 = time.perf_counter(), time.process_time()
        des, info, _ = design_file(CHARACTER, out, progress=False)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    s = info["statistics"]
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in info["timings_s"].items() if k != "total")
    worst = max(c["rms_mm"] / c["span_mm"] for c in info["curves"])
    text = f"""{HEADING}

`python benchmarks/bench_design.py` ({machine()})

| what | wall s | CPU s |
|---|---|---|
| `mechhw design configs/characters/ema_walk.toml`, end to end (budget {ch.time_limit:g} s per curve) | {wall:.1f} | {cpu:.1f} |
| baseline: `synthesize` of its {len(curves)} attachment curves, same budget, summed | {base_wall:.1f} | {base_cpu:.1f} |
| ratio | {wall / base_wall:.2f} | {cpu / base_cpu:.2f} |

Stages of the design run: {stages}; loading the motion database once: {t_db:.1f} s.
Result: {s['driving_mechanisms']} driving mechanisms, {s['components']} components, {s['connections']}
connections, {s['gears']} gears; worst curve rms {100 * worst:.1f} % of its span. Limit 60 s, aim 10 s.
"""
    write_section(HEADING, text)
    print(text)


if __name__ == "__main__":
    main()
