"""The one QApplication of the process, created on first use (PySide6 from the ``gui`` extra)."""

from __future__ import annotations

import gc
import sys

from mechhw.errors import require

require("PySide6", "gui")

from PySide6.QtWidgets import QApplication  # noqa: E402


SWITCH_INTERVAL_S = 0.001  # GIL hand-over: a worker running Python yields to the GUI within ~1 ms


def application(argv: list[str] | None = None) -> QApplication:
    """The running QApplication, or a new one named "mechhw". Shortens Python's thread switch
    interval (default 5 ms) so a worker thread holding the GIL delays the event loop less."""
    app = QApplication.instance()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    if app is None:
        app = QApplication(list(argv) if argv is not None else sys.argv[:1])
        app.setApplicationName("mechhw")
        app.setOrganizationName("mechhw")
    return app


def freeze_heap() -> None:
    """Move every object alive now out of the garbage collector's sight (``gc.freeze``).

    Called once the long-lived data are loaded (the motion database, the library's modules):
    a full collection then no longer walks them. Without it a worker's full collection held
    the GIL, and so the event loop, for 60-130 ms on a 2-core machine.
    """
    gc.freeze()
