"""The interactive designer (PySide6, the ``gui`` extra): windows, widgets and workers.

No design logic lives here: every computation is a call into ``mechhw.jobs.gui`` (and
through it the library), long ones on worker threads that report ``progress(done,
message)`` and stop when ``cancel()`` says so. Import ``mechhw.ui.window`` for the main
window; ``mechhw gui`` starts it.
"""
