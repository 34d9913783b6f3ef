"""Designer responsiveness: event-loop latency while an optimization runs.

A 10 ms precise QTimer runs on the GUI thread; its lateness is each interval between two
timeouts minus 10 ms. Measured while ``jobs.gui.optimize_match`` (the GUI's "Optimize"
button: the best gallery match of the example target, IFT Gauss-Newton with a
``--budget`` s time limit) runs in the window's worker thread, and, as the baseline, while
the same optimization runs on the GUI thread itself. The goal is max lateness < 50 ms
with the worker. Also the idle lateness (nothing running) for reference. Writes the
section "## GUI responsiveness" of benchmarks/RESULTS.md.

Run: QT_QPA_PLATFORM=offscreen python benchmarks/bench_gui.py [--budget S]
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
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np  # noqa: E402
from PySide6.QtCore import QEventLoop, Qt, QTimer  # noqa: E402

from mechhw.files.target import load_target  # noqa: E402
from mechhw.jobs import gui as jobs  # noqa: E402
from mechhw.ui.app import application  # noqa: E402
from mechhw.ui.worker import Worker  # noqa: E402
from results import machine, write_section  # noqa: E402

SECTION = "## GUI responsiveness"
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
    args = ap.parse_args()
    app = application()
    target = load_target(ROOT / "mechhw" / "examples" / "target_curve.csv").points
    match = jobs.gallery(target, k=3)[0]
    # the window's state when "Optimize" is pressed: a design was opened (the solver and its
    # JIT are warm) and the gallery worker imported the synthesis modules
    jobs.load_scene(ROOT / "configs" / "examples" / "fourbar.toml")
    jobs.optimize_match(match, target, time_limit=0.2)
    probe = Probe()

    probe.start()  # idle
    wait(app, 1.0)
    idle = stats(probe.stop())

    worker = Worker(jobs.optimize_match, match, target, time_limit=args.budget)
    loop = QEventLoop()
    worker.finished.connect(loop.quit)
    probe.start()
    t0 = time.perf_counter()
    worker.start()
    loop.exec()
    t_worker = time.perf_counter() - t0
    threaded = stats(probe.stop())
    assert worker.error is None, worker.error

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

    rows = [("idle (nothing running)", idle, 1.0),
            (f"optimization in the worker thread ({t_worker:.1f} s)", threaded, t_worker),
            (f"baseline: the same on the GUI thread ({t_gui:.1f} s)", blocking, t_gui)]
    lines = [f"{machine()}; `python benchmarks/bench_gui.py --budget {args.budget:g}`, offscreen Qt.",
             "",
             f"Lateness of a {PERIOD_MS} ms precise QTimer on the GUI thread while `jobs.gui.optimize_match` "
             f"optimizes the best gallery match ({match.type}) of the example target (goal: max < 50 ms "
             "with the worker).",
             "",
             "| while | timer ticks | max lateness | p99 lateness |",
             "|---|---|---|---|"]
    for name, (mx, p99, n), _ in rows:
        lines.append(f"| {name} | {n} | {mx:.1f} ms | {p99:.1f} ms |")
    lines += ["", f"Worker against GUI thread: max lateness {blocking[0] / max(threaded[0], 1e-9):.0f}x lower."]
    text = "\n".join(lines)
    print(text)
    write_section(SECTION, text)
    return 0 if threaded[0] < 50.0 else 1


if __name__ == "__main__":
    sys.exit(main())
