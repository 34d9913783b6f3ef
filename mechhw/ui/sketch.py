"""Sketch panel: pick an actuation point, sketch its curve, browse the gallery, optimize one.

The gallery holds the best database matches of the sketch (one per mechanism type), each
drawn as its traced curve over the sketch. The picked match is optimized on a worker thread
(progress bar, cancel); the result is compared with the target in the view and either kept
(it becomes the design, undoable) or reverted. With a character open, a sketch made after
picking an actuation's marker replaces that actuation's curve, and "Design character" runs
the whole character design on a worker (it cannot be cancelled yet).
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QSize, Signal
from PySide6.QtGui import QColor, QIcon, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (QDoubleSpinBox, QFormLayout, QHBoxLayout, QLabel, QListWidget, QListWidgetItem,
                               QProgressBar, QPushButton, QVBoxLayout, QWidget)

from mechhw.jobs import gui as jobs
from mechhw.ui.app import freeze_heap
from mechhw.ui.view import path_of
from mechhw.ui.worker import Worker

THUMB = QSize(132, 96)
MATCH_COLOUR = "#1f77b4"
RESULT_COLOUR = "#2ca02c"


def thumbnail(target, curve, size: QSize = THUMB) -> QPixmap:
    """A picture of a match: the target (orange) and the match's curve (blue), fitted."""
    pm = QPixmap(size)
    pm.fill(QColor("white"))
    both = np.concatenate([target, curve])
    lo, hi = both.min(0), both.max(0)
    s = 0.85 * min(size.width() / max(hi[0] - lo[0], 1e-9), size.height() / max(hi[1] - lo[1], 1e-9))
    c = (lo + hi) / 2

    def screen(pts):
        d = (np.asarray(pts) - c) * s
        return np.stack([size.width() / 2 + d[:, 0], size.height() / 2 - d[:, 1]], -1)

    p = QPainter(pm)
    p.setRenderHint(QPainter.Antialiasing)
    p.setPen(QPen(QColor("#ff7f0e"), 2.5))
    p.drawPath(path_of(screen(target)))
    p.setPen(QPen(QColor(MATCH_COLOUR), 1.8))
    p.drawPath(path_of(screen(curve)))
    p.end()
    return pm


class SketchPanel(QWidget):
    """Pick, sketch, gallery, optimize, compare, keep or revert."""

    busy = Signal(bool)

    def __init__(self, document, view, parent=None):
        super().__init__(parent)
        self.doc, self.view = document, view
        self.matches: list = []
        self.proposal = None
        self._worker: Worker | None = None
        self._cancellable = True
        self._for = None  # the target the running gallery / optimization works on
        self._again = False  # the target changed while a worker ran: search again after it
        self._frozen = False  # freeze_heap done

        self.pick_btn = QPushButton("Pick actuation point")
        self.sketch_btn = QPushButton("Sketch curve")
        self.clear_btn = QPushButton("Clear sketch")
        self.path_btn = QPushButton("Use its path as the target")
        self.path_btn.setToolTip("the picked point's current path becomes the target: other mechanisms for the same motion")
        self.find_btn = QPushButton("Find matches")
        self.design_btn = QPushButton("Design character")
        self.gallery = QListWidget()
        self.gallery.setViewMode(QListWidget.IconMode)
        self.gallery.setIconSize(THUMB)
        self.gallery.setResizeMode(QListWidget.Adjust)
        self.gallery.setMinimumHeight(2 * THUMB.height() + 60)
        self.gallery.setWordWrap(True)
        self.budget = QDoubleSpinBox()
        self.budget.setRange(0.5, 120.0)
        self.budget.setValue(6.0)
        self.budget.setSuffix(" s")
        self.optimize_btn = QPushButton("Optimize")
        self.cancel_btn = QPushButton("Cancel")
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.status = QLabel("Pick a point on a body, or sketch a curve.")
        self.status.setWordWrap(True)
        self.keep_btn = QPushButton("Keep")
        self.revert_btn = QPushButton("Revert")

        row1 = QHBoxLayout()
        for b in (self.pick_btn, self.sketch_btn, self.clear_btn):
            row1.addWidget(b)
        form = QFormLayout()
        form.addRow("Budget", self.budget)
        row2 = QHBoxLayout()
        row2.addWidget(self.optimize_btn)
        row2.addWidget(self.cancel_btn)
        row3 = QHBoxLayout()
        row3.addWidget(self.keep_btn)
        row3.addWidget(self.revert_btn)
        lay = QVBoxLayout(self)
        lay.addLayout(row1)
        lay.addWidget(self.path_btn)
        lay.addWidget(self.find_btn)
        lay.addWidget(self.design_btn)
        lay.addWidget(QLabel("Gallery: best database matches, one per mechanism type"))
        lay.addWidget(self.gallery, 1)
        lay.addLayout(form)
        lay.addLayout(row2)
        lay.addWidget(self.progress)
        lay.addWidget(self.status)
        lay.addLayout(row3)

        self.pick_btn.clicked.connect(lambda: self.view.set_mode("pick"))
        self.sketch_btn.clicked.connect(lambda: self.view.set_mode("sketch"))
        self.clear_btn.clicked.connect(self._clear)
        self.path_btn.clicked.connect(self.use_path)
        self.find_btn.clicked.connect(self.find_matches)
        self.design_btn.clicked.connect(self.design_character)
        self.optimize_btn.clicked.connect(self.optimize)
        self.cancel_btn.clicked.connect(self.cancel)
        self.keep_btn.clicked.connect(self.keep)
        self.revert_btn.clicked.connect(self.revert)
        self.gallery.currentRowChanged.connect(self._show_selection)
        self.view.sketched.connect(self._on_sketched)
        self.view.picked.connect(self.doc.set_actuation)
        self.doc.targetChanged.connect(self._on_target_changed)
        self.doc.actuationChanged.connect(self._on_actuation)
        self.doc.characterChanged.connect(self._update_buttons)
        self.doc.sceneChanged.connect(self._update_buttons)
        self._update_buttons()

    # ----- state --------------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._worker is not None

    def _update_buttons(self) -> None:
        has_target = self.doc.target is not None
        self.find_btn.setEnabled(has_target and not self.running)
        s = self.doc.scene
        self.path_btn.setEnabled(s is not None and self.doc.actuation in s.point_names)
        self.optimize_btn.setEnabled(has_target and self.gallery.currentRow() >= 0 and not self.running)
        self.cancel_btn.setEnabled(self.running and self._cancellable)
        self.design_btn.setEnabled(self.doc.character is not None and self.doc.scene is None and not self.running)
        self.keep_btn.setEnabled(self.proposal is not None and not self.running)
        self.revert_btn.setEnabled(self.proposal is not None and not self.running)

    def _overlays(self) -> None:
        ov = []
        row = self.gallery.currentRow()
        if 0 <= row < len(self.matches):
            ov.append((f"match: {self.matches[row].type}", self.matches[row].curve, MATCH_COLOUR))
        if self.proposal is not None:
            ov.append((f"optimized: {self.proposal.type}", self.proposal.curve, RESULT_COLOUR))
        self.view.set_overlays(ov)

    def _clear(self) -> None:
        self.doc.set_target(None)

    def use_path(self) -> None:
        """The picked point's path over the cycle (72 samples) becomes the sketch target."""
        s = self.doc.scene
        if s is not None and self.doc.actuation in s.point_names:
            path = s.trace(self.doc.actuation)
            self.doc.set_target(path[:: max(1, len(path) // 72)])

    def _on_sketched(self, pts) -> None:
        d = self.doc.drawing
        if d is not None and self.doc.scene is None and self.doc.actuation in {a[1] for a in d.actuations}:
            self.doc.set_actuation_curve(self.doc.actuation, pts)
        else:
            self.doc.set_target(pts)

    def _on_target_changed(self) -> None:
        self.view.set_target(self.doc.target)
        self.matches, self.proposal = [], None
        self.gallery.clear()
        self._overlays()
        if self.doc.target is not None:
            if self.running:
                self._again = True
            else:
                self.find_matches()
        self._update_buttons()

    def _on_actuation(self) -> None:
        self.view.set_actuation(self.doc.actuation)
        self._update_buttons()
        if self.doc.actuation and self.doc.scene is None:
            self.status.setText(f"{self.doc.actuation} picked: sketch to replace its actuation curve.")
        elif self.doc.actuation:
            self.status.setText(f"Actuation point {self.doc.actuation}: its current path is dashed; "
                                "sketch the curve it should trace.")

    def _show_selection(self, row: int) -> None:
        self._overlays()
        self._update_buttons()

    # ----- gallery -------------------------------------------------------------------------------------
    def find_matches(self) -> None:
        if self.doc.target is None or self.running:
            return
        self.status.setText("Searching the motion database...")
        self._for = self.doc.target
        self._start(Worker(jobs.gallery, self.doc.target, with_callbacks=False, k=6), self._on_gallery)

    def _on_gallery(self, matches) -> None:
        if not self._frozen:  # the database and the synthesis modules are loaded now
            freeze_heap()
            self._frozen = True
        if self.doc.target is not self._for:  # the sketch changed meanwhile: stale
            return
        self.matches = list(matches)
        self.gallery.clear()
        for m in self.matches:
            item = QListWidgetItem(QIcon(thumbnail(self.doc.target, m.curve)), f"{m.type}\nrms {m.rms:.2g} mm")
            item.setToolTip(f"{m.type}: metric distance {m.distance:.3g}, aligned rms {m.rms:.3g} mm")
            self.gallery.addItem(item)
        self.status.setText(f"{len(self.matches)} matches; pick one and optimize it.")
        if self.matches:
            self.gallery.setCurrentRow(0)

    # ----- character ---------------------------------------------------------------------------------------------
    def design_character(self) -> None:
        if self.running or self.doc.character is None:
            return
        self.progress.setValue(0)
        self.status.setText(f"Designing {self.doc.character.name}: a mechanism per curve, then the gear train...")
        self._start(Worker(jobs.design_character, self.doc.character), self._on_designed, cancellable=False)

    def _on_designed(self, scene) -> None:
        self.progress.setValue(1000)
        self.doc.keep(scene)
        self.status.setText(f"Designed: {len(scene.comp_names)} components; play it, or Edit > Undo.")

    # ----- optimize ------------------------------------------------------------------------------------------
    def optimize(self) -> None:
        row = self.gallery.currentRow()
        if self.running or not 0 <= row < len(self.matches):
            return
        self.proposal = None
        self.progress.setValue(0)
        self.status.setText(f"Optimizing {self.matches[row].type}...")
        self._for = self.doc.target
        self._start(Worker(jobs.optimize_match, self.matches[row], self.doc.target,
                           time_limit=float(self.budget.value())), self._on_optimized)

    def cancel(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
            self.status.setText("Cancelling...")

    def _on_progress(self, done: float, msg: str) -> None:
        self.progress.setValue(int(round(1000 * done)))
        self.status.setText(msg)

    def _on_optimized(self, proposal) -> None:
        if self.doc.target is not self._for:
            return
        self.proposal = proposal
        self.progress.setValue(1000)
        self.status.setText(proposal.summary() + ". Keep it or revert.")
        self._overlays()

    def keep(self) -> None:
        if self.proposal is None:
            return
        self.doc.keep(self.proposal.scene)
        self.proposal = None
        self._overlays()
        self.status.setText("Kept: the optimized mechanism is the design (Edit > Undo brings the old one back).")
        self._update_buttons()

    def revert(self) -> None:
        self.proposal = None
        self._overlays()
        self.status.setText("Reverted.")
        self._update_buttons()

    # ----- workers ---------------------------------------------------------------------------------------
    def _start(self, worker: Worker, on_done, cancellable: bool = True) -> None:
        self._worker = worker
        self._cancellable = cancellable
        worker.progress.connect(self._on_progress)
        worker.done.connect(on_done)
        worker.failed.connect(self._on_failed)
        worker.finished.connect(self._on_finished)
        self.busy.emit(True)
        self._update_buttons()
        worker.start()

    def _on_failed(self, msg: str) -> None:
        self.status.setText(f"Failed: {msg}")

    def _on_finished(self) -> None:
        w, self._worker = self._worker, None
        if w is not None:
            w.deleteLater()
        self.busy.emit(False)
        self._update_buttons()
        if self._again:
            self._again = False
            self.find_matches()

    def shutdown(self) -> None:
        """Cancel and wait for a running worker (the window is closing)."""
        if self._worker is not None:
            self._worker.cancel()
            self._worker.wait()
