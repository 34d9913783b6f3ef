"""The real-time stepper harness beside CPU hogs: at normal priority against SCHED_RR / nice.

Starts ``--hogs`` CPU-bound processes (``python -c "while True: pass"``, killed at the end),
then runs the simavr harness for ``--seconds`` at each setting in turn (interleaved, so both see
the same machine), while a host loop sends STATUS every 20 ms. Per run: the wall time the
harness gave up behind its clock (stats ``lag_total_s``, ``lag_max_s``, ``lag_events``), AVR
seconds per wall second, and the worst and 99th-percentile STATUS round trips.

    python benchmarks/bench_stepper_starvation.py [--seconds 6] [--hogs 2] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.results import machine, write_section  # noqa: E402
from mechhw.drivers.sim.stepper_sim import StepperSim  # noqa: E402
from mechhw.firmware import protocol as P  # noqa: E402
from tests.fakes.stepper_fixtures import RawClient  # noqa: E402

SETTINGS = {"normal": {"rt_priority": 0, "nice": 0}, "default (SCHED_RR 5, else nice -10)": {}}


def one(kw: dict, seconds: float) -> dict:
    """Run one harness with StepperSim keywords ``kw`` for ``seconds`` of wall time."""
    with StepperSim(**kw) as sim:
        c = RawClient(sim.port)
        c.ok(P.req_connect(1))
        c.ok(P.req_set_watchdog(P.WATCHDOG_MAX_MS))
        s0, w0 = sim.stats(), time.monotonic()
        rtt = []
        while time.monotonic() - w0 < seconds:
            t = time.monotonic()
            c.request(P.req_status(), timeout=30.0)
            rtt.append(time.monotonic() - t)
            time.sleep(0.02)
        s1, w1 = sim.stats(), time.monotonic()
        c.close()
    return {"sched": s1["sched"], "lag_total_s": s1["lag_total_s"] - s0["lag_total_s"], "lag_max_s": s1["lag_max_s"],
            "lag_events": s1["lag_events"] - s0["lag_events"], "rate": (s1["sim_s"] - s0["sim_s"]) / (w1 - w0),
            "rtt_max_ms": 1000 * max(rtt), "rtt_p99_ms": 1000 * float(np.percentile(rtt, 99)), "n": len(rtt)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args(argv)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.hogs)]
    rows = []
    try:
        time.sleep(1.0)
        for r in range(a.rounds):
            for name, kw in SETTINGS.items():
                load = os.getloadavg()[0]
                rows.append((name, r + 1, load, one(kw, a.seconds)))
                print(rows[-1], flush=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    lines = [f"{machine()}; {a.hogs} CPU hogs at nice 0 beside the harness, {a.seconds:g} s per run, "
             "a STATUS every 20 ms; runs interleaved.", "",
             "| setting | round | load (1 min) | got | lag given up (s) | worst lag (s) | lag events | "
             "AVR s / wall s | STATUS rtt p99 / max (ms) |", "|---|---|---|---|---|---|---|---|---|"]
    for name, r, load, m in rows:
        lines.append(f"| {name} | {r} | {load:.1f} | {m['sched']} | {m['lag_total_s']:.3f} | {m['lag_max_s']:.3f} | "
                     f"{m['lag_events']} | {m['rate']:.4f} | {m['rtt_p99_ms']:.1f} / {m['rtt_max_ms']:.1f} |")
    text = "\n".join(lines)
    print(text)
    if not a.no_write:
        write_section("## Stepper harness under CPU starvation (bench_stepper_starvation.py)", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
