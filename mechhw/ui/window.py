"""The main window: the motion-plane view, play / pause / scrub, and the side panels.

File menu: open an assembly / design TOML, recent files (kept in QSettings), save (the
assembly TOML the CLI reads). Edit menu: undo / redo of every document edit. The side
panels: Sketch (pick, sketch, gallery, optimize), Hardware (drive the crank, live), Gears
(timing profile and its non-circular pair), Layers (collision-free layering), Metric (the
curve metric's training loop). Errors appear in the red banner above the view.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import QBuffer, QByteArray, QIODevice, QSettings, Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence, QShortcut
from PySide6.QtWidgets import (QDoubleSpinBox, QFileDialog, QHBoxLayout, QLabel, QMainWindow, QPushButton,
                               QScrollArea, QSlider, QTabWidget, QVBoxLayout, QWidget)

from mechhw.errors import MechhwError
from mechhw.ui.app import application
from mechhw.ui.document import Document
from mechhw.ui.gears import GearsPanel
from mechhw.ui.hardware import HardwarePanel
from mechhw.ui.layers import LayersPanel
from mechhw.ui.metric import MetricPanel
from mechhw.ui.sketch import SketchPanel
from mechhw.ui.view import MotionView

PLAY_INTERVAL_MS = 30
SLIDER_STEPS = 1000
MAX_RECENT = 8
TABS = ("sketch", "hardware", "gears", "layers", "metric")


class MainWindow(QMainWindow):
    """mechhw's designer window. ``settings``: where recent files live (default the user's)."""

    def __init__(self, settings: QSettings | None = None, devices=None, parent=None):
        application()
        super().__init__(parent)
        self.settings = settings if settings is not None else QSettings("mechhw", "mechhw")
        self.document = Document(self)
        self.view = MotionView()
        self.banner = QLabel("")
        self.banner.setStyleSheet("QLabel { background: #fdecea; color: #a61b1b; padding: 6px; }")
        self.banner.setWordWrap(True)
        self.banner.hide()

        self.play_btn = QPushButton("Play")
        self.play_btn.setCheckable(True)
        self.slider = QSlider(Qt.Horizontal)
        self.slider.setRange(0, SLIDER_STEPS - 1)
        self.phase_label = QLabel("phase 0.000 rev")
        self.speed = QDoubleSpinBox()
        self.speed.setRange(0.02, 5.0)
        self.speed.setSingleStep(0.05)
        self.speed.setValue(0.25)
        self.speed.setSuffix(" cycles/s")
        bar = QHBoxLayout()
        bar.addWidget(self.play_btn)
        bar.addWidget(self.slider, 1)
        bar.addWidget(self.phase_label)
        bar.addWidget(self.speed)
        centre = QWidget()
        lay = QVBoxLayout(centre)
        lay.addWidget(self.banner)
        lay.addWidget(self.view, 1)
        lay.addLayout(bar)

        self.sketch = SketchPanel(self.document, self.view)
        self.hardware = HardwarePanel(self.document, devices=devices)
        self.gears = GearsPanel(self.document, self.view)
        self.layers = LayersPanel(self.document, self.view)
        self.metric_panel = MetricPanel(self.document)
        self.tabs = QTabWidget()
        for panel, title in ((self.sketch, "Sketch"), (self.hardware, "Hardware"), (self.gears, "Gears"),
                             (self.layers, "Layers"), (self.metric_panel, "Metric")):
            scroll = QScrollArea()  # a panel taller than the window scrolls; the window keeps its size
            scroll.setWidget(panel)
            scroll.setWidgetResizable(True)
            self.tabs.addTab(scroll, title)
        self.tabs.setMinimumWidth(470)
        split = QWidget()
        row = QHBoxLayout(split)
        row.setContentsMargins(0, 0, 0, 0)
        row.addWidget(centre, 1)
        row.addWidget(self.tabs)
        self.setCentralWidget(split)

        self.timer = QTimer(self)
        self.timer.setInterval(PLAY_INTERVAL_MS)
        self.timer.timeout.connect(self.tick)
        self._menus()
        for key in ("Ctrl+E", "Esc"):
            sc = QShortcut(QKeySequence(key), self)
            sc.setContext(Qt.ApplicationShortcut)
            sc.activated.connect(self.hardware.emergency_stop)
        QShortcut(QKeySequence("Space"), self, activated=self.play_btn.toggle)

        self.play_btn.toggled.connect(self.set_playing)
        self.slider.valueChanged.connect(self._on_slider)
        self.document.phaseChanged.connect(self._on_phase)
        self.document.sceneChanged.connect(self._on_scene)
        self.document.characterChanged.connect(self._on_character)
        self.document.fileChanged.connect(self._title)
        self.document.undo.cleanChanged.connect(self._on_clean)
        self.hardware.driving.connect(self._on_driving)
        self.resize(1440, 900)
        self._title()

    # ----- menus ------------------------------------------------------------------------------------------
    def _menus(self) -> None:
        m = self.menuBar().addMenu("&File")
        act = QAction("&Open...", self, shortcut=QKeySequence.Open, triggered=self._open_dialog)
        m.addAction(act)
        self.recent_menu = m.addMenu("Open &Recent")
        m.addAction(QAction("&Save", self, shortcut=QKeySequence.Save, triggered=self._save))
        m.addAction(QAction("Save &As...", self, shortcut=QKeySequence.SaveAs, triggered=self._save_as))
        m.addSeparator()
        m.addAction(QAction("&Quit", self, shortcut=QKeySequence.Quit, triggered=self.close))
        e = self.menuBar().addMenu("&Edit")
        self.undo_action = self.document.undo.createUndoAction(self, "&Undo")
        self.undo_action.setShortcut(QKeySequence.Undo)
        self.redo_action = self.document.undo.createRedoAction(self, "&Redo")
        self.redo_action.setShortcut(QKeySequence.Redo)
        e.addAction(self.undo_action)
        e.addAction(self.redo_action)
        v = self.menuBar().addMenu("&View")
        v.addAction(QAction("&Fit", self, shortcut="F", triggered=self.view.fit))
        self._fill_recent()

    def recent_files(self) -> list[str]:
        v = self.settings.value("recent", [])
        return [v] if isinstance(v, str) else list(v or [])

    def _add_recent(self, path) -> None:
        p = str(Path(path).resolve())
        files = [p] + [f for f in self.recent_files() if f != p]
        self.settings.setValue("recent", files[:MAX_RECENT])
        self._fill_recent()

    def _fill_recent(self) -> None:
        self.recent_menu.clear()
        for f in self.recent_files():
            self.recent_menu.addAction(QAction(f, self, triggered=lambda _=False, f=f: self.open_file(f)))
        self.recent_menu.setEnabled(bool(self.recent_files()))

    def _open_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a design", "", "Assembly, design or character (*.toml)")
        if path:
            self.open_file(path)

    def _save(self) -> None:
        if self.document.path is None:
            self._save_as()
        else:
            self.save_file(self.document.path)

    def _save_as(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save the design", "", "Assembly (*.toml)")
        if path:
            self.save_file(path)

    # ----- files ---------------------------------------------------------------------------------------------
    def show_error(self, msg: str) -> None:
        """Show ``msg`` in the banner (empty hides it)."""
        self.banner.setText(msg)
        self.banner.setVisible(bool(msg))

    def open_file(self, path) -> bool:
        """Open a design file; on failure the error is shown and the old design stays."""
        try:
            self.document.open_path(path)
        except MechhwError as e:
            self.show_error(f"Cannot open {path}: {e}")
            return False
        self.show_error("")
        self._add_recent(path)
        return True

    def save_file(self, path) -> bool:
        try:
            self.document.save(path)
        except (MechhwError, OSError, ValueError) as e:
            self.show_error(f"Cannot save {path}: {e}")
            return False
        self.show_error("")
        self._add_recent(path)
        return True

    def _on_clean(self, _clean: bool) -> None:
        self._title()

    def _on_slider(self, value: int) -> None:
        self.document.set_phase(value / SLIDER_STEPS)

    def _title(self) -> None:
        d = self.document
        name = d.path.name if d.path else (d.scene.name if d.scene else "no design")
        self.setWindowTitle(f"mechhw designer: {name}[*]")
        self.setWindowModified(not d.undo.isClean())

    # ----- playback ----------------------------------------------------------------------------------------------
    def set_playing(self, on: bool) -> None:
        """Play (advance the phase on a timer) or pause."""
        if on and self.document.scene is not None and not self.hardware.running:
            self.timer.start()
            self.play_btn.setText("Pause")
        else:
            self.timer.stop()
            self.play_btn.setText("Play")
            if self.play_btn.isChecked():
                self.play_btn.blockSignals(True)
                self.play_btn.setChecked(False)
                self.play_btn.blockSignals(False)

    def tick(self) -> None:
        """One frame of playback: the phase advances speed x frame time."""
        self.document.set_phase(self.document.phase + self.speed.value() * PLAY_INTERVAL_MS / 1000.0)

    def _on_phase(self, phase: float) -> None:
        self.view.set_phase(phase)
        self.slider.blockSignals(True)
        self.slider.setValue(int(round(phase * SLIDER_STEPS)) % SLIDER_STEPS)
        self.slider.blockSignals(False)
        self.phase_label.setText(f"phase {phase:.3f} rev")

    def _on_scene(self) -> None:
        self.view.set_scene(self.document.scene)
        self.view.set_phase(self.document.phase)

    def _on_character(self) -> None:
        self.view.set_character(self.document.drawing)

    def _on_driving(self, on: bool) -> None:
        if on:
            self.set_playing(False)
        self.play_btn.setEnabled(not on)
        self.slider.setEnabled(not on)

    def show_tab(self, name: str) -> None:
        if name not in TABS:
            raise ValueError(f"unknown tab {name!r} ({', '.join(TABS)})")
        self.tabs.setCurrentIndex(TABS.index(name))

    # ----- pictures, closing ------------------------------------------------------------------------------------
    def render_png(self, size=None) -> bytes:
        """The window drawn at ``size`` (w, h) px, as PNG bytes."""
        if size is not None:
            self.resize(*size)
        self.show()
        app = application()
        app.processEvents()
        self.view.fit()
        app.processEvents()
        img = self.grab().toImage()
        data = QByteArray()
        buf = QBuffer(data)
        buf.open(QIODevice.WriteOnly)
        img.save(buf, "PNG")
        buf.close()
        return bytes(data)

    def closeEvent(self, ev) -> None:
        self.timer.stop()
        self.sketch.shutdown()
        self.hardware.shutdown()
        self.layers.shutdown()
        super().closeEvent(ev)
