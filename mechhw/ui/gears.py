"""Gears panel: edit a timing profile (alpha2 against alpha1) and see its non-circular pair live.

Drag a sample point to move it (one drag is one undo step), double-click empty space to
add a sample, double-click a sample to remove it. Every change rebuilds the pair
(``jobs.gui.profile_pair``, paper Sec. 4.3); the preview turns both pitch curves at the
document's phase: gear 1 by +2 pi u about its axis, gear 2 by -2 pi f(u) about its own.
A profile that does not increase is shown in red with the reason, and no pair is drawn.

Gear train (Sec. 6.1, semi-automatic): place the input gear with a click in the view, then
click two gears to connect them, one pair after the other (``jobs.gui.gear_train``); the
train's pitch circles are drawn in the view, the idlers it added in orange. Each placement
and connection is an undoable edit; a pair that cannot be connected names its binding
constraint.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt
from PySide6.QtGui import QColor, QPainter, QPen, QPolygonF
from PySide6.QtWidgets import (QDoubleSpinBox, QFormLayout, QGroupBox, QHBoxLayout, QLabel, QPushButton, QVBoxLayout,
                               QWidget)

from mechhw.errors import MechhwError
from mechhw.jobs import gui as jobs

HIT_PX = 10.0
GEAR_HIT_PX = 25.0  # a click this close to a gear's centre (or inside its pitch circle) picks it
GIVEN, IDLER, INPUT = "#8c564b", "#ff7f0e", "#1f77b4"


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
    """Timing profile editor, centre distance, the pair it makes and its analysis; the gear train."""

    def __init__(self, document, view=None, parent=None):
        super().__init__(parent)
        self.doc, self.view = document, view
        self.train: list[dict] = []  # GearTrain.result() of the document's pairs
        self._picking: list[str] | None = None  # gears clicked so far while connecting
        self._placing = False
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
        self.place_btn = QPushButton("Place input gear")
        self.connect_btn = QPushButton("Connect two gears")
        self.clear_btn = QPushButton("Clear train")
        self.train_info = QLabel("")
        self.train_info.setWordWrap(True)
        box = QGroupBox("Gear train to the input (Sec. 6.1)")
        bl = QVBoxLayout(box)
        row = QHBoxLayout()
        for b in (self.place_btn, self.connect_btn, self.clear_btn):
            row.addWidget(b)
        bl.addLayout(row)
        bl.addWidget(self.train_info)
        lay.addWidget(box)
        document.profileChanged.connect(self.rebuild)
        self.distance.valueChanged.connect(self.rebuild)
        self.place_btn.clicked.connect(self.place_input)
        self.connect_btn.clicked.connect(self.start_connect)
        self.clear_btn.clicked.connect(self.doc.clear_train)
        document.trainChanged.connect(self.rebuild_train)
        document.sceneChanged.connect(self.rebuild_train)
        if view is not None:
            view.clicked.connect(self._on_click)
        self.rebuild()
        self.rebuild_train()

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

    # ----- gear train ----------------------------------------------------------------------------------------
    def place_input(self) -> None:
        if self.view is not None and self.doc.scene is not None:
            self._placing, self._picking = True, None
            self.view.set_mode("point")
            self.train_info.setText("Click where the input gear's axis goes.")

    def start_connect(self) -> None:
        if self.view is not None and self.doc.scene is not None:
            self._placing, self._picking = False, []
            self.view.set_mode("point")
            self.train_info.setText("Click the first gear.")

    def gear_at(self, xy) -> str | None:
        """The gear (scene gear, input or a train gear) whose centre is nearest the world point
        xy (2,) mm, if the click is within its pitch circle or GEAR_HIT_PX of its centre."""
        best, name = np.inf, None
        for centre, radius, _, n in self._circles():
            d = float(np.hypot(*(np.asarray(centre[:2]) - xy)))
            if (d <= radius or d * self.view.scale <= GEAR_HIT_PX) and d < best:
                best, name = d, n
        return name

    def _on_click(self, xy) -> None:
        if self._placing:
            self._placing = False
            self.doc.set_train_input(xy)
        elif self._picking is not None:
            name = self.gear_at(np.asarray(xy, float))
            if name is None:
                self.train_info.setText("No gear there; click Connect again.")
                self._picking = None
                return
            self._picking.append(name)
            if len(self._picking) == 2:
                a, b = self._picking
                self._picking = None
                if a != b:
                    self.doc.connect_gears(a, b)
            else:
                self.view.set_mode("point")
                self.train_info.setText(f"{name}: now click the gear to connect it to.")

    def _circles(self) -> list:
        """(centre, radius, colour, name) of every gear to draw: the train's, else the scene's."""
        if self.train:
            return [(np.asarray(g["center"][:2]), g["radius"], IDLER if g["role"] == "idler" else
                     (INPUT if g["name"] == "input" else GIVEN), g["name"]) for g in self.train]
        out = [(g["center"][:2], g["radius"], GIVEN, g["name"]) for g in self._scene_gears]
        if self.doc.train_input is not None:
            out.append((np.asarray(self.doc.train_input), 15.0, INPUT, "input"))
        return out

    def rebuild_train(self) -> None:
        """Re-solve the train from the document's input and pairs (GearTrainError shown)."""
        s = self.doc.scene
        self._scene_gears = jobs.scene_gears(s) if s is not None else []
        self.train = []
        msg = ""
        if s is not None and (self.doc.gear_pairs or self.doc.train_input is not None):
            try:
                self.train = jobs.gear_train(self._scene_gears, self.doc.train_input, self.doc.gear_pairs)
            except (MechhwError, ValueError) as e:
                msg = f"<span style='color:#d62728'>{e}</span>"
        if self.train and not any(g["name"] == "input" for g in self.train) and self.doc.train_input is not None:
            self.train.append({"name": "input", "center": [*self.doc.train_input, 0.0], "radius": 15.0,
                               "role": "given", "teeth": None, "meshes_with": []})
        names = ", ".join(f"{g['name']} (omega {g['omega']})" for g in self._scene_gears) or "none"
        steps = "; ".join(f"{a} -> {b}" for a, b in self.doc.gear_pairs)
        idlers = [g["name"] for g in self.train if g["role"] == "idler"]
        self.train_info.setText(msg or f"gears: {names}" + (f"<br>connected: {steps}; {len(idlers)} idler(s) added"
                                                            if steps else ""))
        if self.view is not None:
            self.view.set_gears(self._circles() if s is not None else [])
