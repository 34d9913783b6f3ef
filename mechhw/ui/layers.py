"""Layers panel: layering of the design (paper Sec. 6.2) and its support walls (Sec. 6.3).

The layering (``jobs.gui.layer_scene``: collision sets over the cycle, then the fewest
layers and least pin length by SAT / MaxSAT, then the support walls as ``mechhw build`` plans
them: which wall slots of the layer stack, below it, between two layers or above it, can
hold each ground shaft) runs on a worker; the view then colours every component by its
layer and the list names the components of each layer. The slots are listed with how many
shafts each can hold; the walls start as the build's proposal (the smallest set of slots
that holds every shaft any slot can hold); ticking or unticking a slot is an undoable edit
of the document's walls, and the panel shows which shafts the chosen walls hold and which
are still unsupported. The layering itself is derived from the design: a new design clears it.
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QCheckBox, QDoubleSpinBox, QFormLayout, QLabel, QListWidget, QListWidgetItem, QPushButton,
                               QVBoxLayout, QWidget)

from mechhw.jobs import gui as jobs
from mechhw.ui.worker import Worker

LAYER_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf"]


class LayersPanel(QWidget):
    """Run layering, list the layers, colour the view by layer."""

    def __init__(self, document, view, parent=None):
        super().__init__(parent)
        self.doc, self.view = document, view
        self.layers: jobs.Layers | None = None
        self._worker: Worker | None = None
        self.link_width = QDoubleSpinBox()
        self.link_width.setRange(1.0, 50.0)
        self.link_width.setValue(6.0)
        self.link_width.setSuffix(" mm")
        self.clearance = QDoubleSpinBox()
        self.clearance.setRange(0.0, 10.0)
        self.clearance.setValue(0.5)
        self.clearance.setSuffix(" mm")
        self.run_btn = QPushButton("Run layering")
        self.show_box = QCheckBox("Colour the view by layer")
        self.show_box.setChecked(True)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.list = QListWidget()
        self.walls = QListWidget()
        self.shafts = QLabel("")
        self.shafts.setWordWrap(True)
        form = QFormLayout()
        form.addRow("Link width", self.link_width)
        form.addRow("Clearance", self.clearance)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.run_btn)
        lay.addWidget(self.show_box)
        lay.addWidget(self.status)
        lay.addWidget(self.list, 1)
        lay.addWidget(QLabel("Support wall slots of the layer stack (tick to put a wall there):"))
        lay.addWidget(self.walls, 1)
        lay.addWidget(self.shafts)
        self.run_btn.clicked.connect(self.run)
        self.show_box.toggled.connect(self._apply)
        self.doc.sceneChanged.connect(self._on_scene)
        self.doc.wallsChanged.connect(self._show_walls)
        self.walls.itemChanged.connect(self._on_wall_ticked)
        self._on_scene()

    @property
    def running(self) -> bool:
        return self._worker is not None

    def _on_scene(self) -> None:
        self.layers = None
        self.list.clear()
        self.walls.clear()
        self.shafts.setText("")
        self.status.setText("" if self.doc.scene is not None else "Open or design an assembly first.")
        self.run_btn.setEnabled(self.doc.scene is not None and not self.running)
        self._apply()

    def run(self) -> None:
        if self.running or self.doc.scene is None:
            return
        self.status.setText("Layering...")
        self.run_btn.setEnabled(False)
        w = Worker(jobs.layer_scene, self.doc.scene, width=float(self.link_width.value()),
                   clearance=float(self.clearance.value()))
        self._worker = w
        w.done.connect(self._on_done)
        w.failed.connect(self._on_failed)
        w.progress.connect(self._on_progress)
        w.finished.connect(self._on_finished)
        w.start()

    def _on_progress(self, done: float, msg: str) -> None:
        self.status.setText(msg)

    def _on_done(self, layers) -> None:
        if self.doc.scene is None:
            return
        self.layers = layers
        s = self.doc.scene
        self.status.setText(layers.summary())
        self.list.clear()
        for k in range(layers.result.count):
            names = [s.comp_names[c] for c, v in sorted(layers.layer.items()) if v == k]
            item = QListWidgetItem(f"layer {k}: {', '.join(names)}")
            item.setForeground(QColor(LAYER_COLOURS[k % len(LAYER_COLOURS)]))
            self.list.addItem(item)
        self.walls.blockSignals(True)
        self.walls.clear()
        for k, label in enumerate(layers.slots):
            n = sum(k in r for r in layers.plan.reach.values())
            item = QListWidgetItem(f"slot {k}, {label}: can hold {n} shaft(s)")
            item.setFlags(item.flags() | Qt.ItemIsUserCheckable)
            item.setCheckState(Qt.Unchecked)
            self.walls.addItem(item)
        self.walls.blockSignals(False)
        self.doc.reset_walls(layers.plan.walls)
        self._show_walls()
        self._apply()

    def _on_wall_ticked(self, item) -> None:
        ticked = [k for k in range(self.walls.count()) if self.walls.item(k).checkState() == Qt.Checked]
        if tuple(ticked) != tuple(self.doc.walls):
            self.doc.set_walls(ticked)

    def _show_walls(self) -> None:
        """Tick the document's walls (slots); list the shafts they hold and those left over."""
        if self.layers is None:
            return
        self.walls.blockSignals(True)
        for k in range(self.walls.count()):
            self.walls.item(k).setCheckState(Qt.Checked if k in self.doc.walls else Qt.Unchecked)
        self.walls.blockSignals(False)
        on, off = self.layers.supports(self.doc.walls)
        text = "; ".join(f"{s} on slot {', '.join(map(str, w))}" for s, w in on.items()) or "none"
        miss = ", ".join(off)
        self.shafts.setText(f"supported: {text}" + (f"<br><span style='color:#c0392b'>unsupported: {miss}</span>"
                                                     if off else "<br>every shaft is supported"))

    def _on_failed(self, msg: str) -> None:
        self.status.setText(f"<span style='color:#c0392b'>Failed: {msg}</span>")

    def _on_finished(self) -> None:
        w, self._worker = self._worker, None
        if w is not None:
            w.deleteLater()
        self.run_btn.setEnabled(self.doc.scene is not None)

    def _apply(self) -> None:
        on = self.layers is not None and self.show_box.isChecked()
        self.view.set_layers({c: LAYER_COLOURS[v % len(LAYER_COLOURS)] for c, v in self.layers.layer.items()}
                             if on else None)

    def shutdown(self) -> None:
        if self._worker is not None:
            self._worker.wait()
