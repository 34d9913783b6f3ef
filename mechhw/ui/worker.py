"""A QThread that runs one library call with ``progress`` and ``cancel`` callables.

The call gets ``progress=`` (the ``progress`` signal's emit, safe from the worker thread)
and ``cancel=`` (reads the stop flag :meth:`Worker.cancel` sets). Its return value arrives
in ``done``, an exception's one-line text in ``failed``; both are delivered on the GUI
thread (queued connections).
"""

from __future__ import annotations

import threading
from typing import Callable

from PySide6.QtCore import QThread, Signal


class Worker(QThread):
    """Run ``fn(*args, progress=..., cancel=..., **kw)`` off the GUI thread."""

    progress = Signal(float, str)  # done (0..1), message
    done = Signal(object)
    failed = Signal(str)

    def __init__(self, fn: Callable, *args, parent=None, with_callbacks: bool = True, **kw):
        super().__init__(parent)
        self._fn, self._args, self._kw = fn, args, kw
        self._stop = threading.Event()
        self._with_callbacks = with_callbacks
        self.result = None
        self.error: str | None = None

    def cancel(self) -> None:
        """Ask the call to stop at its next check (it returns what it has)."""
        self._stop.set()

    def cancelled(self) -> bool:
        return self._stop.is_set()

    def run(self) -> None:  # the worker thread
        kw = dict(self._kw)
        if self._with_callbacks:
            kw.update(progress=lambda d, msg="": self.progress.emit(float(d), str(msg)), cancel=self._stop.is_set)
        try:
            self.result = self._fn(*self._args, **kw)
        except Exception as e:  # shown in the window, never swallowed
            self.error = f"{type(e).__name__}: {e}" if not str(e) else str(e)
            self.failed.emit(self.error)
            return
        self.done.emit(self.result)
