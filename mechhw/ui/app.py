"""The one QApplication of the process, created on first use (PySide6 from the ``gui`` extra)."""

from __future__ import annotations

import sys

from mechhw.errors import require

require("PySide6", "gui")

from PySide6.QtWidgets import QApplication  # noqa: E402


def application(argv: list[str] | None = None) -> QApplication:
    """The running QApplication, or a new one named "mechhw"."""
    app = QApplication.instance()
    if app is None:
        app = QApplication(list(argv) if argv is not None else sys.argv[:1])
        app.setApplicationName("mechhw")
        app.setOrganizationName("mechhw")
    return app
