"""One BLAS thread against two for mechhw's linear algebra, on an idle and on a busy machine.

Writes the ``## BLAS threads`` section of benchmarks/RESULTS.md.

    python benchmarks/bench_blas_threads.py [--hogs 2] [--repeat 3]

The work: ``solver.lstsq_step`` (column equilibration, batched reduced QR, triangular solve),
the step of every Newton iteration and of the IFT (``sensitivity.phase_tangent``), on 24
well-conditioned random Jacobians of n x n for n = 60, 201 (a 67-body planar character such
as ema_walk) and 400. Each setting runs in a fresh interpreter with ``OPENBLAS_NUM_THREADS``
set before numpy loads (1: what ``import mechhw`` sets; 2: OpenBLAS's default on this 2-core
machine), alternating, best of ``--repeat`` each; then the same with ``--hogs`` processes
spinning at normal priority beside it (the test suite's busy-machine condition).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
from results import machine, write_section  # noqa: E402

HEADING = "## BLAS threads"
SIZES = (60, 201, 400)
CHILD = """
import json, time, numpy as np
from mechhw.design.solver import lstsq_step
rng = np.random.default_rng(0)
out = {}
for n in %r:
    J = rng.normal(size=(24, n, n)) + 3 * np.eye(n)
    C = rng.normal(size=(24, n))
    lstsq_step(J, C)
    best = min((lambda t: (lstsq_step(J, C), time.perf_counter() - t)[1])(time.perf_counter()) for _ in range(5))
    out[n] = best / 24
print(json.dumps(out))
"""


def _hog():
    while True:
        pass


def run(threads: int) -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    out = subprocess.run([sys.executable, "-c", CHILD % (SIZES,)], env=env, check=True, capture_output=True,
                         text=True, cwd=ROOT.parent)
    return {int(k): v for k, v in json.loads(out.stdout).items()}


def measure(repeat: int) -> dict:
    best = {1: {n: float("inf") for n in SIZES}, 2: {n: float("inf") for n in SIZES}}
    for _ in range(repeat):
        for threads in (1, 2):
            for n, t in run(threads).items():
                best[threads][n] = min(best[threads][n], t)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = [("as found", os.getloadavg()[0], measure(args.repeat))]
    hogs = [multiprocessing.Process(target=_hog, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    try:
        time.sleep(1.0)
        rows.append((f"{args.hogs} CPU hogs beside it", os.getloadavg()[0], measure(args.repeat)))
    finally:
        for h in hogs:
            h.terminate()
    lines = [HEADING, "", f"`python benchmarks/bench_blas_threads.py {' '.join(sys.argv[1:])}` on {machine()}; "
             f"total {time.perf_counter() - t0:.0f} s.", "", __doc__.split("\n\n", 2)[2].strip(), "",
             "| machine | load (1 min) | n | 1 thread, ms a phase | 2 threads, ms a phase | 2 / 1 |",
             "|---|---:|---:|---:|---:|---:|"]
    for what, load, best in rows:
        for n in SIZES:
            lines.append(f"| {what} | {load:.1f} | {n} | {1e3 * best[1][n]:.3f} | {1e3 * best[2][n]:.3f} | "
                         f"{best[2][n] / best[1][n]:.1f} |")
    text = "\n".join(lines) + "\n"
    write_section(HEADING, text)
    print(text)


if __name__ == "__main__":
    main()
