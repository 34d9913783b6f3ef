"""Progress reporting for long jobs: a stage banner (stdout) and a progress bar (tqdm, stderr)."""

from __future__ import annotations

import contextlib
import sys
import time

__all__ = ["bar", "stage"]


@contextlib.contextmanager
def stage(what: str, clock=time.perf_counter):
    """Print ``- what ...`` before the block and its duration in s after it."""
    t = clock()
    print(f"- {what} ...", flush=True)
    yield
    print(f"  ({clock() - t:.2f} s)", flush=True)


class _Bar:
    """``update(n, info)`` on a tqdm bar: n more done, ``info`` shown after the counts."""

    def __init__(self, t):
        self._t = t

    def update(self, n: int = 1, info: str = "") -> None:
        if info:
            self._t.set_postfix_str(info, refresh=False)
        self._t.update(n)


@contextlib.contextmanager
def bar(total: int, label: str = "", stream=None):
    """A progress bar of ``total`` steps (None: a counter) on ``stream`` (default stderr): redrawn at most every
    0.1 s on a terminal, every 2 s (one line each) elsewhere, e.g. a CI log."""
    from tqdm import tqdm

    stream = stream or sys.stderr
    tty = hasattr(stream, "isatty") and stream.isatty()
    with tqdm(total=None if total is None else max(int(total), 1), desc=label, file=stream, mininterval=0.1 if tty else 2.0,
              dynamic_ncols=tty, ncols=None if tty else 100, ascii=not tty, leave=True) as t:
        yield _Bar(t)
