"""Gears panel: edit a timing profile (alpha2 against alpha1) and see its non-circular pair live.

Drag a sample point to move it (one drag is one undo step), double-click empty space to
add a sample, double-click a sample to remove it. Every change rebuilds the pair
(``jobs.gui.profile_pair``, paper Sec. 4.3); the preview turns both pitch curves at the
document's phase: gear 1 by +2 pi u about its axis, gear 2 by -2 pi f(u) about its own.
A profile that does not increase is shown in red with the reason, and no pair is drawn.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt
from PySide6.QtGui import QColor, QPainter, QPen, QPolygonF
from PySide6.QtWidgets import QDoubleSpinBox, QFormLayout, QLabel, QVBoxLayout, QWidget

from mechhw.errors import MechhwError
from mechhw.jobs import gui as jobs

HIT_PX = 10.0


class ProfileEditor(QWidget):
    """alpha2 (output, rev) against alpha1 (input, rev) on the unit square, samples draggable."""

    def __init__(self, document, parent=None):
        super().__init__(parent)
        self.doc = document
        self.setMinimumSize(240, 240)
        self._drag: int | None = None
        self._drags = 0
        self.valid = True
        self.curve: np.ndarray | None = None  # (n, 2) f over the cycle
        document.profileChanged.connect(self.update)
        document.phaseChanged.connect(self._on_phase)

    def _on_phase(self, _phase: float) -> None:
        self.update()

    def _box(self):
        s = min(self.width(), self.height()) - 30
        return 22.0, 8.0, float(s)

    def to_screen(self, a, b):
        x0, y0, s = self._box()
        return x0 + s * np.asarray(a), y0 + s * (1 - np.asarray(b))

    def to_profile(self, x, y):
        x0, y0, s = self._box()
        return float(np.clip((x - x0) / s, 0.01, 0.99)), float(np.clip(1 - (y - y0) / s, 0.0, 1.0))

    def _hit(self, x, y) -> int | None:
        a, b = self.doc.profile
        sx, sy = self.to_screen(a, b)
        d = np.hypot(sx - x, sy - y)
        return int(np.argmin(d)) if len(d) and d.min() <= HIT_PX else None

    def mousePressEvent(self, ev) -> None:
        if ev.button() == Qt.LeftButton:
            self._drag = self._hit(ev.position().x(), ev.position().y())
            self._drags += 1

    def mouseMoveEvent(self, ev) -> None:
        if self._drag is None:
            return
        a, b = (v.copy() for v in self.doc.profile)
        a[self._drag], b[self._drag] = self.to_profile(ev.position().x(), ev.position().y())
        self.doc.set_profile(a, b, merge_id=1000 + self._drags)  # one drag merges into one undo step

    def mouseReleaseEvent(self, ev) -> None:
        self._drag = None

    def mouseDoubleClickEvent(self, ev) -> None:
        x, y = ev.position().x(), ev.position().y()
        a, b = self.doc.profile
        k = self._hit(x, y)
        if k is not None:
            if len(a) > 1:
                self.doc.set_profile(np.delete(a, k), np.delete(b, k))
            return
        na, nb = self.to_profile(x, y)
        if np.any(np.isclose(a, na)):
            return
        self.doc.set_profile(np.append(a, na), np.append(b, nb))

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        p.fillRect(self.rect(), QColor("white"))
        x0, y0, s = self._box()
        p.setPen(QPen(QColor("#bbb"), 1))
        p.drawRect(int(x0), int(y0), int(s), int(s))
        p.setPen(QPen(QColor("#ddd"), 1, Qt.DashLine))
        p.drawLine(QPointF(*self.to_screen(0, 0)), QPointF(*self.to_screen(1, 1)))
        p.setPen(QColor("#333"))
        p.drawText(int(x0), int(y0 + s + 16), "alpha1 (input) [rev]; alpha2 (output) up")
        if self.curve is not None:
            p.setPen(QPen(QColor("#1f77b4"), 2))
            sx, sy = self.to_screen(self.curve[:, 0], self.curve[:, 1])
            p.drawPolyline(QPolygonF([QPointF(float(a), float(b)) for a, b in zip(sx, sy)]))
        a, b = self.doc.profile
        col = QColor("#2ca02c") if self.valid else QColor("#d62728")
        p.setBrush(col)
        p.setPen(QPen(col.darker(140), 1))
        for x, y in zip(*self.to_screen(a, b)):
            p.drawEllipse(QPointF(float(x), float(y)), 5, 5)
        u = self.doc.phase
        p.setPen(QPen(QColor("#888"), 1, Qt.DotLine))
        p.drawLine(QPointF(*self.to_screen(u, 0)), QPointF(*self.to_screen(u, 1)))
        p.end()


class PairView(QWidget):
    """The two pitch curves at the document's phase, centres on a horizontal line."""

    def __init__(self, document, parent=None):
        super().__init__(parent)
        self.doc = document
        self.setMinimumSize(240, 160)
        self.pair = None  # (NoncircularPair, u, c1, c2)
        document.phaseChanged.connect(self._on_phase)

    def _on_phase(self, _phase: float) -> None:
        self.update()

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        p.fillRect(self.rect(), QColor("white"))
        if self.pair is None:
            p.setPen(QColor("#d62728"))
            p.drawText(10, 20, "no pair: fix the profile")
            p.end()
            return
        pair, u, c1, c2 = self.pair
        A = pair.distance
        rmax = max(np.abs(c1).max(), np.abs(c2).max())
        s = min(self.width() / (A + 2 * rmax), self.height() / (2 * rmax)) * 0.9
        ox = self.width() / 2 - s * A / 2
        oy = self.height() / 2
        ph = self.doc.phase
        turns = ((c1, 0.0, 2 * np.pi * ph, "#1f77b4"), (c2, A, -2 * np.pi * (float(pair.profile(ph)) - 0.0), "#ff7f0e"))
        for curve, cx, ang, colour in turns:
            c, sn = np.cos(ang), np.sin(ang)
            w = curve @ np.array([[c, sn], [-sn, c]])
            poly = QPolygonF([QPointF(ox + s * (cx + x), oy - s * y) for x, y in w])
            poly.append(poly[0])
            p.setPen(QPen(QColor(colour), 2))
            p.drawPolyline(poly)
            p.setBrush(QColor(colour))
            p.drawEllipse(QPointF(ox + s * cx, oy), 3, 3)
            p.setBrush(Qt.NoBrush)
            p.drawLine(QPointF(ox + s * cx, oy), QPointF(ox + s * (cx + w[0, 0]), oy - s * w[0, 1]))
        p.setPen(QColor("#333"))
        p.drawText(8, self.height() - 8, f"centre distance {A:g} mm; phase {ph:.3f} -> {float(pair.profile(ph)) % 1:.3f} rev")
        p.end()


class GearsPanel(QWidget):
    """Timing profile editor, centre distance, the pair it makes and its analysis."""

    def __init__(self, document, parent=None):
        super().__init__(parent)
        self.doc = document
        self.editor = ProfileEditor(document)
        self.pair_view = PairView(document)
        self.distance = QDoubleSpinBox()
        self.distance.setRange(5.0, 1000.0)
        self.distance.setValue(60.0)
        self.distance.setSuffix(" mm")
        self.info = QLabel("")
        self.info.setWordWrap(True)
        form = QFormLayout()
        form.addRow("Centre distance", self.distance)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel("Timing profile: drag points; double-click adds or removes one"))
        lay.addWidget(self.editor, 1)
        lay.addLayout(form)
        lay.addWidget(self.pair_view, 1)
        lay.addWidget(self.info)
        document.profileChanged.connect(self.rebuild)
        self.distance.valueChanged.connect(self.rebuild)
        self.rebuild()

    def rebuild(self) -> None:
        """Rebuild the pair from the document's profile (the reason shown if it cannot be made)."""
        a, b = self.doc.profile
        try:
            pair, u, c1, c2 = jobs.profile_pair(a, b, float(self.distance.value()))
        except (MechhwError, ValueError) as e:
            self.editor.valid, self.editor.curve, self.pair_view.pair = False, None, None
            self.info.setText(f"<span style='color:#d62728'>{e}</span>")
        else:
            self.editor.valid = True
            self.editor.curve = np.stack([u, pair.profile(u)], -1)
            self.pair_view.pair = (pair, u, c1, c2)
            r1, r2 = pair.radii(u)
            self.info.setText(f"pitch radii: gear 1 {r1.min():.1f}..{r1.max():.1f} mm, gear 2 "
                              f"{r2.min():.1f}..{r2.max():.1f} mm; arc length {pair.arc_length():.1f} mm")
        self.editor.update()
        self.pair_view.update()
