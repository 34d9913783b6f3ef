"""The 2-D view of the motion plane: the design at the current phase, its traces, the sketch.

Without a simulated design it draws an open character at its drawn pose (part outlines,
pins, input axis, actuation curves).

World coordinates are mm with y up; the view keeps a scale (px per mm) and the world point
at its centre. The wheel zooms about the cursor, a left drag pans (middle drag pans in any
mode). In "pick" mode a click picks the nearest point of a moving body; in "sketch" mode a
drag draws a curve, emitted in mm when the button is released.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QColor, QPainter, QPainterPath, QPen, QPolygonF
from PySide6.QtWidgets import QWidget

PICK_RADIUS_PX = 14.0
MIN_SKETCH_POINTS = 8
COMP_COLOURS = ["#4c72b0", "#55a868", "#c44e52", "#8172b2", "#ccb974", "#64b5cd", "#8c8c8c", "#e17c05"]


class MotionView(QWidget):
    """Draws a ``jobs.gui.Scene`` at a phase, plus a sketch, overlays and a picked point."""

    picked = Signal(str)  # "comp.point"
    clicked = Signal(object)  # (2,) mm, in "point" mode
    sketched = Signal(object)  # (m, 2) mm
    viewChanged = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(480, 360)
        self.setMouseTracking(False)
        self.setFocusPolicy(Qt.StrongFocus)
        self.scene = None
        self.character = None  # jobs.gui.CharacterDrawing, drawn while there is no scene
        self.layer_colours: dict | None = None  # component index -> colour (layering result)
        self.gears: list = []  # (centre (2,) mm, radius mm, colour, name): a gear train drawn as circles
        self.phase = 0.0
        self.target: np.ndarray | None = None
        self.actuation: str | None = None
        self.overlays: list[tuple[str, np.ndarray, str]] = []  # (label, (n, 2) mm, colour)
        self.scale = 4.0  # px per mm
        self.centre = np.zeros(2)  # world mm at the widget centre
        self.mode = "view"
        self._drag = None  # (screen pos, centre at press)
        self._stroke: list[np.ndarray] = []

    # ----- transforms ------------------------------------------------------------------------------
    def to_screen(self, xy) -> np.ndarray:
        """Screen px (..., 2) of world points (..., 2) mm."""
        xy = np.asarray(xy, float)
        c = np.array([self.width() / 2.0, self.height() / 2.0])
        d = (xy - self.centre) * self.scale
        return np.stack([c[0] + d[..., 0], c[1] - d[..., 1]], -1)

    def to_world(self, px) -> np.ndarray:
        """World mm (2,) of a screen point (x, y) px."""
        px = np.asarray(px, float)
        return self.centre + np.array([px[0] - self.width() / 2.0, self.height() / 2.0 - px[1]]) / self.scale

    def fit(self, margin: float = 0.12) -> None:
        """Zoom and pan so the scene, the sketch and the overlays fill the view."""
        boxes = []
        if self.scene is not None:
            boxes.append(self.scene.bounds())
        elif self.character is not None:
            boxes.append(self.character.bounds())
        for centre, radius, _, _ in self.gears:
            c = np.asarray(centre, float)[:2]
            boxes.append(np.concatenate([c - radius, c + radius]))
        for pts in [self.target] + [o[1] for o in self.overlays]:
            if pts is not None and len(pts):
                boxes.append(np.concatenate([np.min(pts, 0), np.max(pts, 0)]))
        if not boxes:
            return
        b = np.array(boxes)
        lo, hi = b[:, :2].min(0), b[:, 2:].max(0)
        size = np.maximum(hi - lo, 1.0)
        self.centre = (lo + hi) / 2.0
        self.scale = float(min(self.width() / size[0], self.height() / size[1]) * (1.0 - 2 * margin))
        self.update()
        self.viewChanged.emit()

    # ----- content ------------------------------------------------------------------------------------
    def set_scene(self, scene, fit: bool = True) -> None:
        self.scene = scene
        if fit:
            self.fit()
        self.update()

    def set_character(self, drawing, fit: bool = True) -> None:
        self.character = drawing
        if fit and self.scene is None:
            self.fit()
        self.update()

    def set_gears(self, gears) -> None:
        """Draw gears as pitch circles: [(centre (2,) mm, radius mm, colour, name)]."""
        self.gears = list(gears)
        self.update()

    def set_layers(self, colours: dict | None) -> None:
        """Colour components by layer ({component index: colour}); None: default colours."""
        self.layer_colours = colours
        self.update()

    def set_phase(self, phase: float) -> None:
        self.phase = float(phase) % 1.0
        self.update()

    def set_target(self, pts) -> None:
        self.target = None if pts is None else np.asarray(pts, float)
        self.update()

    def set_actuation(self, point: str | None) -> None:
        self.actuation = point
        self.update()

    def set_overlays(self, overlays) -> None:
        self.overlays = list(overlays)
        self.update()

    def set_mode(self, mode: str) -> None:
        if mode not in ("view", "pick", "sketch", "point"):
            raise ValueError(f"unknown mode {mode!r}")
        self.mode = mode
        self.setCursor(Qt.CrossCursor if mode != "view" else Qt.OpenHandCursor)

    # ----- mouse --------------------------------------------------------------------------------------
    def wheelEvent(self, ev) -> None:
        f = 1.15 ** (ev.angleDelta().y() / 120.0)
        p = ev.position()
        before = self.to_world((p.x(), p.y()))
        self.scale = float(np.clip(self.scale * f, 1e-3, 1e4))
        after = self.to_world((p.x(), p.y()))
        self.centre = self.centre + before - after  # the point under the cursor stays put
        self.update()
        self.viewChanged.emit()

    def mousePressEvent(self, ev) -> None:
        p = ev.position()
        if ev.button() == Qt.MiddleButton or (ev.button() == Qt.LeftButton and self.mode == "view"):
            self._drag = (np.array([p.x(), p.y()]), self.centre.copy())
        elif ev.button() == Qt.LeftButton and self.mode == "pick":
            name = self.nearest_point((p.x(), p.y()))
            if name is not None:
                self.set_mode("view")
                self.picked.emit(name)
        elif ev.button() == Qt.LeftButton and self.mode == "point":
            self.set_mode("view")
            self.clicked.emit(self.to_world((p.x(), p.y())))
        elif ev.button() == Qt.LeftButton and self.mode == "sketch":
            self._stroke = [self.to_world((p.x(), p.y()))]

    def mouseMoveEvent(self, ev) -> None:
        p = ev.position()
        if self._drag is not None:
            start, c0 = self._drag
            d = (np.array([p.x(), p.y()]) - start) / self.scale
            self.centre = c0 + np.array([-d[0], d[1]])
            self.update()
            self.viewChanged.emit()
        elif self.mode == "sketch" and self._stroke:
            w = self.to_world((p.x(), p.y()))
            if np.linalg.norm(w - self._stroke[-1]) * self.scale >= 2.0:
                self._stroke.append(w)
                self.update()

    def mouseReleaseEvent(self, ev) -> None:
        if self._drag is not None:
            self._drag = None
            return
        if self.mode == "sketch" and self._stroke:
            pts = np.array(self._stroke)
            self._stroke = []
            self.update()
            if len(pts) >= MIN_SKETCH_POINTS:
                self.set_mode("view")
                self.sketched.emit(pts)

    def nearest_point(self, px) -> str | None:
        """The "comp.point" of a moving body nearest the screen point px, within the pick radius."""
        if self.scene is None:
            if self.character is None:
                return None
            names = list(self.character.points)
            xy = self.to_screen(np.array([self.character.points[n] for n in names]))
            d = np.linalg.norm(xy - np.asarray(px, float), axis=1)
            k = int(np.argmin(d))
            return names[k] if d[k] <= PICK_RADIUS_PX else None
        s = self.scene
        xy = self.to_screen(s.at(self.phase))
        moving = np.array([c not in s.fixed for c in s.point_comp])
        d = np.linalg.norm(xy - np.asarray(px, float), axis=1)
        d[~moving] = np.inf
        k = int(np.argmin(d)) if len(d) else -1
        return s.point_names[k] if k >= 0 and d[k] <= PICK_RADIUS_PX else None

    # ----- painting -------------------------------------------------------------------------------------
    def _poly(self, pts, closed: bool = False) -> QPolygonF:
        sp = self.to_screen(pts)
        poly = QPolygonF([QPointF(float(x), float(y)) for x, y in sp])
        if closed and len(sp):
            poly.append(QPointF(float(sp[0, 0]), float(sp[0, 1])))
        return poly

    def _grid(self, p: QPainter) -> None:
        step = 10.0 ** np.ceil(np.log10(40.0 / self.scale))  # >= 40 px between lines
        lo = self.to_world((0, self.height()))
        hi = self.to_world((self.width(), 0))
        p.setPen(QPen(QColor("#ececec"), 1))
        for x in np.arange(np.floor(lo[0] / step) * step, hi[0] + step, step):
            sx = self.to_screen([x, 0])[0]
            p.drawLine(QPointF(sx, 0), QPointF(sx, self.height()))
        for y in np.arange(np.floor(lo[1] / step) * step, hi[1] + step, step):
            sy = self.to_screen([0, y])[1]
            p.drawLine(QPointF(0, sy), QPointF(self.width(), sy))
        p.setPen(QColor("#888"))
        p.drawText(8, self.height() - 8, f"grid {step:g} mm")

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        p.fillRect(self.rect(), QColor("white"))
        self._grid(p)
        s = self.scene
        if s is not None:
            for j in range(s.markers.shape[1]):
                p.setPen(QPen(QColor("#9ecae1"), 1.5))
                p.drawPolyline(self._poly(s.markers[:, j], closed=True))
            if self.actuation in s.point_names:
                pen = QPen(QColor("#e6550d"), 1.5, Qt.DashLine)
                p.setPen(pen)
                p.drawPolyline(self._poly(s.trace(self.actuation), closed=True))
            xy = s.at(self.phase)
            for i in range(len(s.comp_names)):
                pts = xy[s.point_comp == i]
                if not len(pts):
                    continue
                if i in s.fixed:
                    p.setPen(QPen(QColor("black"), 1))
                    p.setBrush(QColor("#333"))
                    for q in self.to_screen(pts):
                        tri = QPolygonF([QPointF(q[0], q[1] - 7), QPointF(q[0] - 6, q[1] + 5), QPointF(q[0] + 6, q[1] + 5)])
                        p.drawPolygon(tri)
                    continue
                col = QColor(COMP_COLOURS[i % len(COMP_COLOURS)] if self.layer_colours is None
                             else self.layer_colours.get(i, "#999999"))
                p.setPen(QPen(col, 3))
                p.setBrush(Qt.NoBrush)
                p.drawPolyline(self._poly(pts, closed=len(pts) > 2))
                p.setBrush(QColor("white"))
                p.setPen(QPen(col.darker(130), 1.5))
                for q in self.to_screen(pts):
                    p.drawEllipse(QPointF(q[0], q[1]), 3.5, 3.5)
            p.setBrush(QColor("#d62728"))
            p.setPen(Qt.NoPen)
            k = s.index(self.phase)
            for q in self.to_screen(s.markers[k]):
                p.drawEllipse(QPointF(q[0], q[1]), 4.5, 4.5)
            if self.actuation in s.point_names:
                q = self.to_screen(xy[s.point_names.index(self.actuation)])
                p.setBrush(Qt.NoBrush)
                p.setPen(QPen(QColor("#e6550d"), 2.5))
                p.drawEllipse(QPointF(q[0], q[1]), 9, 9)
        if s is None and self.character is not None:
            self._paint_character(p)
        for centre, radius, colour, name in self.gears:
            q = self.to_screen(np.asarray(centre, float)[None])[0]
            p.setBrush(Qt.NoBrush)
            p.setPen(QPen(QColor(colour), 2, Qt.DashLine))
            p.drawEllipse(QPointF(q[0], q[1]), radius * self.scale, radius * self.scale)
            p.setPen(QColor(colour))
            p.drawText(QPointF(q[0] + 4, q[1] - 4), name)
        for label, pts, colour in self.overlays:
            p.setPen(QPen(QColor(colour), 2.2))
            p.setBrush(Qt.NoBrush)
            p.drawPolyline(self._poly(pts, closed=True))
        if self.target is not None and len(self.target):
            p.setPen(QPen(QColor("#ff7f0e"), 3, Qt.SolidLine, Qt.RoundCap, Qt.RoundJoin))
            p.drawPolyline(self._poly(self.target, closed=True))
        if self._stroke:
            p.setPen(QPen(QColor("#ff7f0e"), 2, Qt.DotLine))
            p.drawPolyline(self._poly(np.array(self._stroke)))
        self._legend(p)
        p.end()

    def _paint_character(self, p: QPainter) -> None:
        c = self.character
        for i, (name, outline, is_body) in enumerate(c.parts):
            col = QColor("#bdbdbd") if is_body else QColor(COMP_COLOURS[i % len(COMP_COLOURS)]).lighter(150)
            p.setBrush(col)
            p.setPen(QPen(col.darker(160), 1.5))
            p.drawPolygon(self._poly(outline))
        p.setBrush(QColor("white"))
        p.setPen(QPen(QColor("#333"), 1.5))
        for q in self.to_screen(c.pins):
            p.drawEllipse(QPointF(q[0], q[1]), 4, 4)
        q = self.to_screen(c.input[None])[0]
        p.setPen(QPen(QColor("black"), 2))
        p.drawLine(QPointF(q[0] - 8, q[1]), QPointF(q[0] + 8, q[1]))
        p.drawLine(QPointF(q[0], q[1] - 8), QPointF(q[0], q[1] + 8))
        for name, key, marker, curve in c.actuations:
            hot = key == self.actuation
            p.setPen(QPen(QColor("#9467bd"), 2.5 if hot else 1.5, Qt.DashLine))
            p.setBrush(Qt.NoBrush)
            p.drawPolyline(self._poly(curve, closed=True))
            m = self.to_screen(marker[None])[0]
            p.setBrush(QColor("#9467bd"))
            p.drawEllipse(QPointF(m[0], m[1]), 5, 5)
            p.setPen(QColor("#4a2a7a"))
            p.drawText(QPointF(m[0] + 8, m[1] - 6), name)
        if self.actuation in c.points:
            m = self.to_screen(c.points[self.actuation][None])[0]
            p.setBrush(Qt.NoBrush)
            p.setPen(QPen(QColor("#e6550d"), 2.5))
            p.drawEllipse(QPointF(m[0], m[1]), 9, 9)

    def _legend(self, p: QPainter) -> None:
        rows = []
        if self.scene is not None:
            rows.append(("#d62728", f"{self.scene.name}: phase {self.phase:.3f} rev"))
        elif self.character is not None:
            rows.append(("#9467bd", f"character {self.character.name}: actuation curves (Design builds it)"))
        if self.target is not None:
            rows.append(("#ff7f0e", "sketched target"))
        rows += [(c, label) for label, _, c in self.overlays]
        if self.gears:
            rows.append(("#8c564b", f"gear train: {len(self.gears)} gears (pitch circles)"))
        if self.mode != "view":
            rows.append(("#000000", {"pick": "click a point on a moving body",
                                     "sketch": "drag to sketch the curve",
                                     "point": "click a position"}[self.mode]))
        y = 18
        for colour, text in rows:
            p.setPen(QPen(QColor(colour), 3))
            p.drawLine(10, y - 4, 28, y - 4)
            p.setPen(QColor("#222"))
            p.drawText(34, y, text)
            y += 18


def path_of(pts) -> QPainterPath:
    """A QPainterPath through points (n, 2) (for thumbnails)."""
    path = QPainterPath()
    if len(pts):
        path.moveTo(float(pts[0][0]), float(pts[0][1]))
        for x, y in pts[1:]:
            path.lineTo(float(x), float(y))
        path.closeSubpath()
    return path
