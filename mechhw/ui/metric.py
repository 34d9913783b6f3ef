"""Metric panel: the paper's interactive loop for training the curve metric (Sec. 5.2).

Stage 1: nine random curves; select two and label them similar or different. Stage 2 (once
both labels exist and the metric is trained): random pairs three at a time, each coloured
by its class under the current metric (similar, probably similar, probably different,
different); flag any as similar or different. Labelled pairs whose distance falls in the
two uncertain classes come back to be kept or dismissed. Every label is an undoable edit;
the metric is re-solved (SLSQP, milliseconds) after each. "Save metric" writes the metric
JSON that ``mechhw db build --metric`` reads, and the pairs next to it.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor, QPainter, QPen
from PySide6.QtWidgets import (QFileDialog, QGridLayout, QGroupBox, QHBoxLayout, QLabel, QPushButton, QVBoxLayout,
                               QWidget)

from mechhw.errors import MechhwError
from mechhw.jobs import gui as jobs
from mechhw.ui.view import path_of

CLASS_COLOURS = {"similar": "#2ca02c", "probably similar": "#98df8a", "probably different": "#ffbb78",
                 "different": "#d62728"}


class CurveTile(QWidget):
    """One curve (m, 2) mm and its anchor, fitted into the tile; click toggles selection."""

    clicked = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setFixedSize(118, 84)
        self.curve: np.ndarray | None = None
        self.anchor: np.ndarray | None = None
        self.selected = False
        self.border = "#cccccc"

    def set_curve(self, curve, anchor) -> None:
        self.curve, self.anchor, self.selected = np.asarray(curve, float), np.asarray(anchor, float), False
        self.update()

    def mousePressEvent(self, ev) -> None:
        if ev.button() == Qt.LeftButton and self.curve is not None:
            self.clicked.emit()

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        p.fillRect(self.rect(), QColor("#fff8e6" if self.selected else "white"))
        p.setPen(QPen(QColor("#ff7f0e" if self.selected else self.border), 4 if self.selected else 3))
        p.drawRect(self.rect().adjusted(1, 1, -2, -2))
        if self.curve is not None:
            pts = np.vstack([self.curve, self.anchor[None]])
            lo, hi = pts.min(0), pts.max(0)
            s = 0.8 * min(self.width() / max(hi[0] - lo[0], 1e-9), self.height() / max(hi[1] - lo[1], 1e-9))
            c = (lo + hi) / 2

            def screen(q):
                d = (np.atleast_2d(q) - c) * s
                return np.stack([self.width() / 2 + d[:, 0], self.height() / 2 - d[:, 1]], -1)

            p.setPen(QPen(QColor("#1f77b4"), 1.8))
            p.drawPath(path_of(screen(self.curve)))
            a = screen(self.anchor)[0]
            p.setPen(QPen(QColor("black"), 1.5))
            p.drawLine(int(a[0]) - 4, int(a[1]), int(a[0]) + 4, int(a[1]))
            p.drawLine(int(a[0]), int(a[1]) - 4, int(a[0]), int(a[1]) + 4)
        p.end()


class PairRow(QWidget):
    """Two tiles, the pair's class under the metric, and two label buttons."""

    def __init__(self, left: str, right: str, parent=None):
        super().__init__(parent)
        self.a, self.b = CurveTile(), CurveTile()
        self.label = QLabel("")
        self.label.setMinimumWidth(110)
        self.yes, self.no = QPushButton(left), QPushButton(right)
        lay = QHBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        for w in (self.a, self.b, self.label, self.yes, self.no):
            lay.addWidget(w)
        self.set_pair(None)

    def set_pair(self, pair, cls: str | None = None, distance: float | None = None) -> None:
        """pair: (curve a, anchor a, curve b, anchor b) or None (row hidden)."""
        self.pair = pair
        self.setVisible(pair is not None)
        if pair is None:
            return
        self.a.set_curve(pair[0], pair[1])
        self.b.set_curve(pair[2], pair[3])
        colour = CLASS_COLOURS.get(cls, "#cccccc")
        self.a.border = self.b.border = colour
        self.label.setText(f"<b style='color:{colour}'>{cls or ''}</b><br>d = {distance:.2f}" if cls else "")


class MetricPanel(QWidget):
    """Label curve pairs, retrain the metric after each label, save it."""

    def __init__(self, document, parent=None, seed: int = 0):
        super().__init__(parent)
        self.doc = document
        self.seed = seed
        self.trained = None
        self.pool: tuple[list, np.ndarray] = ([], np.zeros((0, 2)))
        self.uncertain: list[int] = []

        self.new_btn = QPushButton("Nine new curves")
        self.tiles = [CurveTile() for _ in range(9)]
        grid = QGridLayout()
        for k, t in enumerate(self.tiles):
            grid.addWidget(t, k // 3, k % 3)
            t.clicked.connect(self._toggle)
        self.similar_btn = QPushButton("Selected two: similar")
        self.different_btn = QPushButton("Selected two: different")
        row = QHBoxLayout()
        row.addWidget(self.similar_btn)
        row.addWidget(self.different_btn)
        g1 = QGroupBox("1. Pick similar and different pairs")
        l1 = QVBoxLayout(g1)
        l1.addWidget(self.new_btn)
        l1.addLayout(grid)
        l1.addLayout(row)

        self.next_btn = QPushButton("Show three pairs")
        self.rows = [PairRow("similar", "different") for _ in range(3)]
        self.reconfirm = PairRow("keep", "dismiss")
        g2 = QGroupBox("2. Check the metric: flag pairs; keep or dismiss uncertain labels")
        l2 = QVBoxLayout(g2)
        l2.addWidget(self.next_btn)
        for r in self.rows:
            l2.addWidget(r)
        l2.addWidget(QLabel("Uncertain under the current metric:"))
        l2.addWidget(self.reconfirm)

        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.save_btn = QPushButton("Save metric...")
        lay = QVBoxLayout(self)
        lay.addWidget(g1)
        lay.addWidget(g2)
        lay.addWidget(self.status)
        lay.addWidget(self.save_btn)
        lay.addStretch(1)

        self.new_btn.clicked.connect(self.new_curves)
        self.similar_btn.clicked.connect(self._label_selected_similar)
        self.different_btn.clicked.connect(self._label_selected_different)
        self.next_btn.clicked.connect(self.show_pairs)
        for r in self.rows:
            r.yes.clicked.connect(self._flag_similar)
            r.no.clicked.connect(self._flag_different)
        self.reconfirm.yes.clicked.connect(self._keep)
        self.reconfirm.no.clicked.connect(self._dismiss)
        self.save_btn.clicked.connect(self._save_dialog)
        self.doc.pairsChanged.connect(self.retrain)
        self.new_curves()
        self.retrain()

    # ----- stage 1 ----------------------------------------------------------------------------------------
    def new_curves(self) -> None:
        self.seed += 1
        curves, anchors = jobs.training_curves(self.seed, 9)
        for t, c, a in zip(self.tiles, curves, anchors):
            t.set_curve(c, a)
        self._buttons()

    def selected(self) -> list[int]:
        return [k for k, t in enumerate(self.tiles) if t.selected]

    def _toggle(self) -> None:
        t = self.sender()
        if not t.selected and len(self.selected()) >= 2:
            return
        t.selected = not t.selected
        t.update()
        self._buttons()

    def _buttons(self) -> None:
        two = len(self.selected()) == 2
        self.similar_btn.setEnabled(two)
        self.different_btn.setEnabled(two)
        self.next_btn.setEnabled(self.trained is not None)
        self.save_btn.setEnabled(self.trained is not None)

    def label_selected(self, similar: bool) -> None:
        i, j = self.selected()
        a, b = self.tiles[i], self.tiles[j]
        self._add(a.curve, a.anchor, b.curve, b.anchor, similar)
        for t in (a, b):
            t.selected = False
            t.update()
        self._buttons()

    def _label_selected_similar(self) -> None:
        self.label_selected(True)

    def _label_selected_different(self) -> None:
        self.label_selected(False)

    def _add(self, ca, aa, cb, ab, similar: bool) -> None:
        self.doc.set_pairs(self.doc.pairs.add(ca, aa, cb, ab, similar), "label a similar pair" if similar
                           else "label a different pair")

    # ----- the metric -------------------------------------------------------------------------------------------
    def retrain(self) -> None:
        """Re-solve the metric on the document's pairs (needs a similar and a different one)."""
        ps = self.doc.pairs
        s, d = int(ps.similar.sum()), int((~ps.similar).sum())
        counts = f"{s} similar, {d} different pairs"
        if s == 0 or d == 0:
            self.trained = None
            self.status.setText(f"{counts}: label at least one of each to train the metric.")
        else:
            try:
                self.trained = jobs.train_pairs(ps, self.trained)
            except MechhwError as e:
                self.trained = None
                self.status.setText(f"<span style='color:#c0392b'>{counts}: {e}</span>")
            else:
                w = ", ".join(f"{n} {x:.3g}" for n, x in zip(self.trained.names, self.trained.weights))
                self.status.setText(f"{counts}; metric version {self.trained.version} "
                                    f"(SLSQP {1e3 * self.trained.info['slsqp_seconds']:.1f} ms): {w}")
        self._refresh_uncertain()
        self._buttons()

    # ----- stage 2 -----------------------------------------------------------------------------------------------
    def show_pairs(self) -> None:
        """Three random pairs of fresh curves, coloured by class under the current metric."""
        if self.trained is None:
            return
        from mechhw.design.metric import classify

        self.seed += 1
        curves, anchors = jobs.training_curves(self.seed, 6)
        a, b = curves[:3], curves[3:]
        d = jobs.pair_distances(self.trained, a, anchors[:3], b, anchors[3:])
        for k, r in enumerate(self.rows):
            r.set_pair((a[k], anchors[k], b[k], anchors[3 + k]), str(classify(d[k], self.trained.gamma)), float(d[k]))

    def _flag(self, row: PairRow, similar: bool) -> None:
        if row.pair is None:
            return
        ca, aa, cb, ab = row.pair
        row.set_pair(None)
        self._add(ca, aa, cb, ab, similar)

    def _flag_similar(self) -> None:
        self._flag(self._row_of(self.sender()), True)

    def _flag_different(self) -> None:
        self._flag(self._row_of(self.sender()), False)

    def _row_of(self, button) -> PairRow:
        return next(r for r in self.rows if button in (r.yes, r.no))

    def _refresh_uncertain(self) -> None:
        from mechhw.design.metric import pair_terms, to_reconfirm

        ps = self.doc.pairs
        self.uncertain = [] if self.trained is None else [int(k) for k in to_reconfirm(self.trained, ps)]
        self._dist = None if self.trained is None else np.sqrt(pair_terms(ps, self.trained.n_samples) @ self.trained.weights)
        self._show_uncertain()

    def _show_uncertain(self) -> None:
        """Show the first labelled pair still to reconfirm (its class now, and its label)."""
        from mechhw.design.metric import classify

        if not self.uncertain:
            self.reconfirm.set_pair(None)
            return
        ps, k = self.doc.pairs, self.uncertain[0]
        i, j = ps.pairs[k]
        d = float(self._dist[k])
        self.reconfirm.set_pair((ps.curves[i], ps.anchors[i], ps.curves[j], ps.anchors[j]),
                                str(classify(d, self.trained.gamma)), d)
        label = "similar" if ps.similar[k] else "different"
        self.reconfirm.label.setText(self.reconfirm.label.text() + f"<br>labelled {label}")

    def _keep(self) -> None:
        if self.uncertain:
            self.uncertain.pop(0)
            self._show_uncertain()

    def _dismiss(self) -> None:
        if self.uncertain:
            self.doc.set_pairs(self.doc.pairs.drop([self.uncertain[0]]), "dismiss a labelled pair")

    # ----- saving ------------------------------------------------------------------------------------------------
    def save(self, path) -> list:
        """Write the metric JSON and the pairs next to it (see ``jobs.gui.save_metric_files``)."""
        if self.trained is None:
            raise ValueError("no trained metric yet")
        files = jobs.save_metric_files(self.trained, self.doc.pairs, path)
        self.status.setText(self.status.text() + f"<br>saved {', '.join(str(f) for f in files)}")
        return files

    def _save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save the metric", "metric.json", "Metric (*.json)")
        if path:
            try:
                self.save(path)
            except (MechhwError, OSError, ValueError) as e:
                self.status.setText(f"<span style='color:#c0392b'>cannot save {path}: {e}</span>")
