"""Designer responsiveness: event-loop latency while an optimization runs.

A 10 ms precise QTimer runs on the GUI thread; its lateness is each interval between two
timeouts minus 10 ms. Measured while ``jobs.gui.optimize_match`` (the GUI's "Optimize"
button: the best gallery match of the example target, IFT Gauss-Newton with a
``--budget`` s time limit) runs in the window's worker thread, and, as the baseline, while
the same optimization runs on the GUI thread itself. The goal is max lateness < 50 ms
with the worker (every run of ``--repeat``). Also the idle lateness (nothing running) for
reference, and a control: a separate process sleeping 10 ms meanwhile (the machine's own
scheduling noise). Writes the
section "## GUI responsiveness" of benchmarks/RESULTS.md.

Run: python benchmarks/bench_gui.py [--budget S] [--repeat N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np  # noqa: E402
from PySide6.QtCore import QEventLoop, Qt, QTimer  # noqa: E402

from mechhw.files.target import load_target  # noqa: E402
from mechhw.jobs import gui as jobs  # noqa: E402
from mechhw.ui.app import application, freeze_heap  # noqa: E402
from mechhw.ui.worker import Worker  # noqa: E402
from results import machine, write_section  # noqa: E402

SECTION = "## GUI responsiveness"
CONTROL = """
import sys, time
end = time.perf_counter() + float(sys.argv[1])
last = time.perf_counter()
out = []
while last < end:
    time.sleep(0.01)
    now = time.perf_counter()
    out.append(max(now - last - 0.01, 0.0))
    last = now
print(" ".join(f"{x:.6f}" for x in out))
"""
PERIOD_MS = 10


class Probe:
    """Records the lateness (s) of every timeout of a 10 ms precise timer."""

    def __init__(self):
        self.timer = QTimer()
        self.timer.setTimerType(Qt.PreciseTimer)
        self.timer.setInterval(PERIOD_MS)
        self.timer.timeout.connect(self._tick)
        self.times: list[float] = []

    def _tick(self) -> None:
        self.times.append(time.perf_counter())

    def start(self) -> None:
        self.times = [time.perf_counter()]
        self.timer.start()

    def stop(self) -> np.ndarray:
        """Lateness (n,) s of every interval, the one still open at the stop included (a
        blocked loop fires no timeouts at all: its one interval is the whole block)."""
        self.times.append(time.perf_counter())
        self.timer.stop()
        return np.maximum(np.diff(self.times) - PERIOD_MS / 1000.0, 0.0)


def wait(app, seconds: float) -> None:
    loop = QEventLoop()
    QTimer.singleShot(int(seconds * 1000), loop.quit)
    loop.exec()


def stats(late: np.ndarray) -> tuple[float, float, int]:
    """(max ms, p99 ms, ticks)."""
    return float(late.max() * 1e3), float(np.percentile(late, 99) * 1e3), len(late)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=3.0, help="optimization time limit in s (default 3)")
    ap.add_argument("--repeat", type=int, default=3, help="worker runs (default 3)")
    args = ap.parse_args()
    app = application()
    target = load_target(ROOT / "mechhw" / "examples" / "target_curve.csv").points
    match = jobs.gallery(target, k=3)[0]
    # the window's state when "Optimize" is pressed: a design was opened (the solver and its
    # JIT are warm), the gallery worker loaded the database and imported the synthesis
    # modules, and the sketch panel froze the heap (``ui.app.freeze_heap``)
    jobs.load_scene(ROOT / "configs" / "examples" / "fourbar.toml")
    jobs.optimize_match(match, target, time_limit=0.2)
    freeze_heap()  # as the sketch panel does after its first gallery
    probe = Probe()

    probe.start()  # idle
    wait(app, 1.0)
    idle = stats(probe.stop())

    # control: an independent process sleeping 10 ms over the same span sees the machine's own
    # scheduling delays (helpers share its 2 cores); a spike seen there is not the GUI's doing
    span = args.repeat * (args.budget + 2.0) + 1.0
    control = subprocess.Popen([sys.executable, "-c", CONTROL, str(span)], stdout=subprocess.PIPE, text=True)
    threaded, t_worker = [], []
    for _ in range(args.repeat):  # a shared machine: the worst of a few runs, each reported
        worker = Worker(jobs.optimize_match, match, target, time_limit=args.budget)
        loop = QEventLoop()
        worker.finished.connect(loop.quit)
        probe.start()
        t0 = time.perf_counter()
        worker.start()
        loop.exec()
        t_worker.append(time.perf_counter() - t0)
        threaded.append(stats(probe.stop()))
        assert worker.error is None, worker.error

    c_late = np.array([float(x) for x in control.communicate()[0].split()])
    c_stats = stats(c_late)

    def on_gui_thread():
        jobs.optimize_match(match, target, time_limit=args.budget)
        loop2.quit()

    loop2 = QEventLoop()
    probe.start()
    t0 = time.perf_counter()
    QTimer.singleShot(0, on_gui_thread)
    loop2.exec()
    t_gui = time.perf_counter() - t0
    blocking = stats(probe.stop())

    rows = [("idle (nothing running)", idle)]
    rows += [(f"optimization in the worker thread, run {k + 1} ({t:.1f} s)", st)
             for k, (st, t) in enumerate(zip(threaded, t_worker))]
    rows.append((f"control: a separate process sleeping {PERIOD_MS} ms during the worker runs", c_stats))
    rows.append((f"baseline: the same on the GUI thread ({t_gui:.1f} s)", blocking))
    worst = max(st[0] for st in threaded)
    lines = [f"{machine()}, load average {os.getloadavg()[0]:.1f}; `python benchmarks/bench_gui.py --budget "
             f"{args.budget:g} --repeat {args.repeat}`, offscreen Qt, Python switch interval "
             f"{sys.getswitchinterval() * 1e3:g} ms (set by `ui.app.application`).",
             "",
             f"Lateness of a {PERIOD_MS} ms precise QTimer on the GUI thread while `jobs.gui.optimize_match` "
             f"optimizes the best gallery match ({match.type}) of the example target (goal: max < 50 ms "
             "with the worker).",
             "",
             "| while | timer ticks | max lateness | p99 lateness |",
             "|---|---|---|---|"]
    for name, (mx, p99, n) in rows:
        lines.append(f"| {name} | {n} | {mx:.1f} ms | {p99:.1f} ms |")
    lines += ["", f"Worst worker run against the GUI thread: max lateness {blocking[0] / max(worst, 1e-9):.0f}x lower."]
    text = "\n".join(lines)
    print(text)
    write_section(SECTION, text)
    return 0 if worst < 50.0 else 1


if __name__ == "__main__":
    sys.exit(main())
