"""Highest step rate the stepper firmware sustains under simavr, vs Klipper on the same chip.

For each rate a single constant-interval segment of ~0.25 s is queued (with serial
traffic: a status poll every 10 ms, as the driver does while feeding). A rate is
sustained when the firmware counts no missed deadline (a step > 10 us late), the
harness sees exactly the queued number of STEP edges, and the rate it measures on
the pin is within 0.1 % of the command. The figures go to benchmarks/RESULTS.md
under "## Stepper firmware (simavr)" (only that section is replaced).

Baselines: the same sweep, in the same run, on the firmware of a git revision
(``--baseline-ref``, default HEAD: the committed firmware, built into a temporary
directory), so a firmware change shows as a ratio; and Klipper's published step-rate
benchmark, about 157k steps/s on a 16 MHz AVR (ATmega2560/328P class).

Run: python benchmarks/bench_stepper.py [--quick] [--baseline-ref REF | --no-baseline]
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mechhw.drivers.sim.stepper_sim import StepperSim, toolchain_missing  # noqa: E402
from mechhw.firmware import protocol as P  # noqa: E402
from tests.fakes.stepper_fixtures import RawClient  # noqa: E402
sys.path.insert(0, str(Path(__file__).resolve().parent))
from results import write_section as write_results_section  # noqa: E402

KLIPPER_AVR_STEPS_PER_S = 157_000
SECTION = "## Stepper firmware (simavr)"
RESULTS = ROOT / "benchmarks" / "RESULTS.md"


def trial(sim: StepperSim, c: RawClient, rate: float, seconds: float, traffic: bool) -> dict:
    interval = max(P.MIN_INTERVAL, int(round(P.TICK_HZ / rate)))
    count = int(min(65535, max(200, rate * seconds)))
    st0 = c.status()
    sim.mark()
    c.ok(P.req_set_clock(st0.clock + P.TICK_HZ // 20))
    c.ok(P.req_queue_step(P.DIR_POSITIVE, interval, count, 0))
    t_end = time.monotonic() + 0.05 + count * interval / P.TICK_HZ + 0.05
    while time.monotonic() < t_end:
        if traffic:
            c.status()
        time.sleep(0.01)
    st = c.wait_idle(10)
    s = sim.stats()
    measured = (s["w_steps"] - 1) * P.TICK_HZ / max(1, s["w_last_cycle"] - s["w_first_cycle"])
    commanded = P.TICK_HZ / interval
    missed = (st.missed - st0.missed) & 0xFFFF
    ok = missed == 0 and s["w_steps"] == count and abs(measured / commanded - 1) < 1e-3
    return dict(rate=commanded, interval=interval, count=count, missed=missed, pin_steps=s["w_steps"],
                measured=measured, ok=ok, min_interval=s["w_min_interval_cycles"])


def baseline_elf(ref: str, tmp: Path) -> Path:
    """Build the firmware of git revision ``ref`` into ``tmp`` (read-only use of git)."""
    src = tmp / "firmware"
    src.mkdir()
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", f"{ref}:mechhw/firmware"],
                           capture_output=True, text=True, check=True).stdout.split()
    for name in names:
        if name.endswith((".c", ".h")) or name == "Makefile":
            blob = subprocess.run(["git", "-C", str(ROOT), "show", f"{ref}:mechhw/firmware/{name}"],
                                  capture_output=True, check=True).stdout
            (src / name).write_bytes(blob)
    subprocess.run(["make", "-s", "-C", str(src), f"BUILD={tmp / 'build'}"], check=True, capture_output=True)
    return tmp / "build" / "stepper.elf"


def sweep(quick: bool, elf: Path | None = None) -> tuple[list[dict], float]:
    with StepperSim(elf=elf) as sim:
        c = RawClient(sim.port)
        c.ok(P.req_connect(1))
        c.ok(P.req_set_watchdog(60000))
        c.ok(P.req_enable(True))
        rows = []
        coarse = [5_000, 10_000, 20_000, 30_000, 40_000, 50_000, 60_000, 70_000, 80_000, 100_000, 125_000, 157_000]
        last_ok = 0.0
        first_bad = None
        for r in coarse:
            row = trial(sim, c, r, 0.25, traffic=True)
            rows.append(row)
            if row["ok"]:
                last_ok = row["rate"]
            else:
                first_bad = r
                break
        if first_bad and not quick:  # bisect to 1 kHz
            lo, hi = last_ok, float(first_bad)
            while hi - lo > 1000:
                mid = 0.5 * (lo + hi)
                row = trial(sim, c, mid, 0.25, traffic=True)
                rows.append(row)
                lo, hi = (row["rate"], hi) if row["ok"] else (lo, mid)
            last_ok = lo
        # the best rate again, without serial traffic, to show the link's share
        if last_ok:
            rows.append(dict(trial(sim, c, last_ok, 0.5, traffic=False), note="no traffic"))
        c.close()
    return rows, last_ok


def _table(rows: list[dict]) -> list[str]:
    lines = [
        "| commanded steps/s | interval ticks | steps | missed | pin steps | pin-measured steps/s | min interval (cycles) | sustained |",
        "|---:|---:|---:|---:|---:|---:|---:|:--:|",
    ]
    for r in rows:
        note = f" ({r['note']})" if r.get("note") else ""
        lines.append(f"| {r['rate']:.0f}{note} | {r['interval']} | {r['count']} | {r['missed']} | {r['pin_steps']} | "
                     f"{r['measured']:.1f} | {r['min_interval']} | {'yes' if r['ok'] else 'no'} |")
    return lines


def write_section(rows: list[dict], best: float, base: tuple[str, list[dict], float] | None = None) -> str:
    ratio = best / KLIPPER_AVR_STEPS_PER_S
    lines = [
        SECTION,
        "",
        f"Run {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC on {platform.machine()}, "
        f"`python benchmarks/bench_stepper.py`. Real firmware ELF (ATmega328P @ 16 MHz) under simavr; "
        "truth from the harness's STEP pin edges. Sustained = 0 missed deadlines (step > 10 us late), "
        "exact pin count, pin-measured rate within 0.1 % of the command, with a status poll every 10 ms.",
        "",
        f"**Highest sustained rate: {best / 1000:.1f} k steps/s** = {ratio:.2f} x Klipper's ~157 k steps/s "
        "on the same class of chip (Klipper: hand-tuned ISR, 16-bit timer math; ours: plain C, 32-bit clock).",
        "",
    ]
    if base is not None:
        ref, _, base_best = base
        lines += [f"Same run, the firmware of `{ref}` (built from git): **{base_best / 1000:.1f} k steps/s**; "
                  f"this tree / that = **{best / base_best:.3f}**.", ""]
    lines += _table(rows)
    if base is not None:
        lines += ["", f"Baseline firmware (`{base[0]}`), same run:", ""] + _table(base[1])
    lines.append("")
    section = "\n".join(lines)
    write_results_section(SECTION, section)
    return section


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarse sweep only")
    ap.add_argument("--no-write", action="store_true", help="print, do not touch RESULTS.md")
    ap.add_argument("--baseline-ref", default="HEAD", help="git revision whose firmware is the same-run baseline")
    ap.add_argument("--no-baseline", action="store_true", help="only this tree's firmware")
    a = ap.parse_args(argv)
    why = toolchain_missing()
    if why:
        print(f"skipped: {why}")
        return 0
    base = None
    if not a.no_baseline:
        with tempfile.TemporaryDirectory() as tmp:
            base_rows, base_best = sweep(a.quick, baseline_elf(a.baseline_ref, Path(tmp)))
        base = (a.baseline_ref, base_rows, base_best)
    rows, best = sweep(a.quick)
    if a.no_write:
        for r in rows:
            print(r)
        print("best", best, "ratio", best / KLIPPER_AVR_STEPS_PER_S)
    else:
        print(write_section(rows, best, base))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
