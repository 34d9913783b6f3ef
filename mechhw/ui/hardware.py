"""Hardware panel: connect a device, turn the crank, watch the design follow the measured phase.

The run's schedule is that of ``mechhw drive``: constant speed, the Gears tab's timing
profile, or torque-limited.

The device files are those of ``configs/devices/`` (the simulated servo first). Connecting
and running happen on worker threads; every telemetry sample moves the view to the
**measured** crank phase and adds the measured torque to the plot, over the torque the
simulation predicts at the measured phase and speed. E-stop (button, Ctrl+E or Esc in the
window) cuts motor power from any state; errors are shown in the panel in red.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, Signal
from PySide6.QtGui import QColor, QPainter, QPen, QPolygonF
from PySide6.QtWidgets import (QComboBox, QDoubleSpinBox, QFormLayout, QHBoxLayout, QLabel, QPushButton,
                               QVBoxLayout, QWidget)

from mechhw.jobs import gui as jobs
from mechhw.ui.worker import Worker


class TorquePlot(QWidget):
    """Torque (N m) against input phase (rev): predicted line, measured dots."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumHeight(180)
        self.curve: tuple[np.ndarray, np.ndarray] | None = None  # predicted at steady speed
        self.measured: list[tuple[float, float]] = []  # (phase, torque)
        self.predicted: list[tuple[float, float]] = []  # prediction at the measured phase and speed

    def clear(self) -> None:
        self.measured, self.predicted = [], []
        self.update()

    def _range(self):
        ys = [t for _, t in self.measured + self.predicted]
        if self.curve is not None:
            ys += list(self.curve[1])
        ys = [y for y in ys if math.isfinite(y)]
        if not ys:
            return -1.0, 1.0
        lo, hi = min(ys), max(ys)
        pad = 0.1 * max(hi - lo, 1e-3)
        return lo - pad, hi + pad

    def paintEvent(self, ev) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        p.fillRect(self.rect(), QColor("white"))
        w, h, m = self.width(), self.height(), 34
        lo, hi = self._range()

        def sx(u):
            return m + (w - m - 8) * u

        def sy(t):
            return h - 20 - (h - 32) * (t - lo) / (hi - lo)

        p.setPen(QPen(QColor("#bbb"), 1))
        p.drawRect(m, 12, w - m - 8, h - 32)
        if lo < 0 < hi:
            p.drawLine(QPointF(sx(0), sy(0)), QPointF(sx(1), sy(0)))
        p.setPen(QColor("#333"))
        p.drawText(4, 22, f"{hi:.2g}")
        p.drawText(4, h - 20, f"{lo:.2g}")
        p.drawText(m, h - 4, "torque N m over the cycle: predicted (line), measured (red)")
        if self.curve is not None:
            u, t = self.curve
            p.setPen(QPen(QColor("#1f77b4"), 2))
            p.drawPolyline(QPolygonF([QPointF(sx(a), sy(b)) for a, b in zip(u, t)]))
        p.setPen(QPen(QColor("#9467bd"), 3))
        for a, b in self.predicted[-2000:]:
            p.drawPoint(QPointF(sx(a), sy(b)))
        p.setPen(QPen(QColor("#d62728"), 4))
        for a, b in self.measured[-2000:]:
            if math.isfinite(b):
                p.drawPoint(QPointF(sx(a), sy(b)))
        p.end()


class HardwarePanel(QWidget):
    """Device, speed, connect / run / stop / e-stop, live status and the torque plot."""

    sample = Signal(float, float, float, float)  # t s, crank phase rev, speed rev/s, torque N m (nan: none)
    driving = Signal(bool)
    stopFailed = Signal(str)

    def __init__(self, document, parent=None, devices=None):
        super().__init__(parent)
        self.doc = document
        self.session: jobs.HardwareSession | None = None
        self._worker: Worker | None = None
        self.samples: list[tuple[float, float, float, float]] = []

        self.device = QComboBox()
        for path in (jobs.device_files() if devices is None else devices):
            self.device.addItem(Path(path).name, str(path))
        self.device.setEditable(True)
        self.rpm = QDoubleSpinBox()
        self.rpm.setRange(0.5, 120.0)
        self.rpm.setValue(20.0)
        self.rpm.setSuffix(" rpm")
        self.kind = QComboBox()
        self.kind.addItems(["constant", "timing", "torque-limited"])
        self.kind.setToolTip("timing: the crank follows the Gears tab's timing profile; "
                             "torque-limited: the fastest the motor can within its torque-speed line")
        self.cycles = QDoubleSpinBox()
        self.cycles.setRange(0.1, 1000.0)
        self.cycles.setValue(2.0)
        self.cycles.setSuffix(" rev")
        self.connect_btn = QPushButton("Connect")
        self.disconnect_btn = QPushButton("Disconnect")
        self.run_btn = QPushButton("Run")
        self.stop_btn = QPushButton("Stop")
        self.estop_btn = QPushButton("E-STOP  (Ctrl+E / Esc)")
        self.estop_btn.setStyleSheet("QPushButton { background: #c0392b; color: white; font-weight: bold; padding: 8px; }")
        self.error = QLabel("")
        self.error.setStyleSheet("color: #c0392b;")
        self.error.setWordWrap(True)
        self.live = QLabel("not connected")
        self.live.setWordWrap(True)
        self.plot = TorquePlot()

        form = QFormLayout()
        form.addRow("Device", self.device)
        form.addRow("Crank speed", self.rpm)
        form.addRow("Schedule", self.kind)
        form.addRow("Turn", self.cycles)
        row1 = QHBoxLayout()
        row1.addWidget(self.connect_btn)
        row1.addWidget(self.disconnect_btn)
        row2 = QHBoxLayout()
        row2.addWidget(self.run_btn)
        row2.addWidget(self.stop_btn)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addLayout(row1)
        lay.addLayout(row2)
        lay.addWidget(self.estop_btn)
        lay.addWidget(self.error)
        lay.addWidget(self.live)
        lay.addWidget(self.plot, 1)

        self.connect_btn.clicked.connect(self.connect_device)
        self.disconnect_btn.clicked.connect(self.disconnect_device)
        self.run_btn.clicked.connect(self.run)
        self.stop_btn.clicked.connect(self.stop)
        self.estop_btn.clicked.connect(self.emergency_stop)
        self.sample.connect(self._on_sample)
        self.stopFailed.connect(self.show_error)
        self.doc.sceneChanged.connect(self._on_scene)
        self._update_buttons()

    # ----- state ------------------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._worker is not None

    def _update_buttons(self) -> None:
        idle = not self.running
        have = self.session is not None
        self.connect_btn.setEnabled(idle and not have and self.doc.scene is not None)
        self.disconnect_btn.setEnabled(idle and have)
        self.run_btn.setEnabled(idle and have)
        self.stop_btn.setEnabled(have)

    def show_error(self, msg: str) -> None:
        self.error.setText(msg)

    def _on_scene(self) -> None:
        if self.session is not None and not self.running:
            self.disconnect_device()  # the device was set up for the old design's load
        self._update_buttons()

    # ----- actions --------------------------------------------------------------------------------------------
    def connect_device(self) -> None:
        if self.running or self.session is not None or self.doc.scene is None:
            return
        path = self.device.currentData() or self.device.currentText()
        self.error.setText("")
        self.live.setText(f"connecting to {path} ...")
        scene, design = self.doc.scene, self.doc.saved_design

        def connect(progress=None, cancel=None):
            s = jobs.HardwareSession(path, scene, design)
            s.connect()
            return s

        self._start(Worker(connect), self._on_connected)

    def _on_connected(self, session) -> None:
        self.session = session
        self.live.setText(f"connected: {session.cfg.name} ({session.cfg.kind}, port {session.cfg.port})")

    def disconnect_device(self) -> None:
        s, self.session = self.session, None
        if s is not None:
            try:
                s.close()
            except Exception as e:  # shown, not swallowed
                self.show_error(f"closing {s.cfg.name}: {e}")
            self.live.setText("disconnected")
        self._update_buttons()

    def run(self) -> None:
        if self.running or self.session is None:
            return
        s, rpm, cycles = self.session, float(self.rpm.value()), float(self.cycles.value())
        kind = self.kind.currentText()
        profile = self.doc.profile if kind == "timing" else None
        self.error.setText("")
        self.samples = []
        self.plot.clear()
        self.plot.curve = s.steady_curve(rpm)
        emit = self.sample.emit

        def turn(progress=None, cancel=None):
            s.driver.enable()

            def on_sample(t, tel):
                emit(float(t), float(tel.phase), float(tel.velocity_rps),
                     float("nan") if tel.torque_Nm is None else float(tel.torque_Nm))

            return s.run(rpm, cycles, on_sample, kind=kind, profile=profile)

        self.live.setText(f"turning {cycles:g} rev, {kind} schedule at {rpm:g} rpm ...")
        self.driving.emit(True)
        self._start(Worker(turn), self._on_run_done)

    def _on_sample(self, t: float, phase: float, vel: float, torque: float) -> None:
        if self.session is None or self.doc.scene is None:
            return
        self.samples.append((t, phase, vel, torque))
        u = self.doc.scene.phase_of_crank(phase)
        pred = float(self.session.predicted_torque([phase], [vel])[0])
        self.doc.set_phase(u)  # the view follows the measured crank
        self.plot.measured.append((u, torque))
        self.plot.predicted.append((u, pred))
        self.plot.update()
        tq = "not measured" if not math.isfinite(torque) else f"{torque:.3f} N m"
        self.live.setText(f"t {t:.2f} s: crank {phase:.3f} rev (design phase {u:.3f}), {60 * vel:.1f} rpm; "
                          f"torque {tq}, predicted {pred:.3f} N m")

    def _on_run_done(self, samples) -> None:
        self.live.setText(self.live.text() + f"  [done: {len(samples)} samples]")

    def stop(self) -> None:
        """Decelerate and hold (the run ends at its next tick)."""
        if self.session is not None:
            threading.Thread(target=self._guarded, args=(self.session.stop,), daemon=True).start()

    def emergency_stop(self) -> None:
        """Cut motor power now; never blocks the window (the driver's e-stop runs on its own thread)."""
        self.live.setText("E-STOP: motor unpowered")
        if self.session is not None:
            threading.Thread(target=self._guarded, args=(self.session.emergency_stop,), daemon=True).start()

    def _guarded(self, fn) -> None:
        try:
            fn()
        except Exception as e:  # a failing stop is shown, not swallowed
            self.stopFailed.emit(f"stop failed: {e}")

    # ----- workers -----------------------------------------------------------------------------------------
    def _start(self, worker: Worker, on_done) -> None:
        self._worker = worker
        worker.done.connect(on_done)
        worker.failed.connect(self.show_error)
        worker.finished.connect(self._on_finished)
        self._update_buttons()
        worker.start()

    def _on_finished(self) -> None:
        w, self._worker = self._worker, None
        if w is not None:
            w.deleteLater()
        self.driving.emit(False)
        self._update_buttons()

    def shutdown(self) -> None:
        """Stop the motor, wait for the worker and close the device (the window is closing)."""
        if self.session is not None and self.session.driver is not None:
            try:
                self.session.emergency_stop()
            except Exception:
                pass
        if self._worker is not None:
            self._worker.wait()
        self.disconnect_device()
