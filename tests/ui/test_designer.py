"""The designer window, driven by simulated mouse and keyboard events (pytest-qt, offscreen).

Truth used: the four-bar's crank point B = A + 12 mm (cos 2 pi u, sin 2 pi u) (closed form,
configs/examples/fourbar.toml); world <-> screen mapping recomputed here from the view's
scale and centre; an independent re-simulation of the kept mechanism; the PNG header.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QEvent, QPointF, QSettings, Qt  # noqa: E402
from PySide6.QtGui import QMouseEvent, QWheelEvent  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

import mechhw  # noqa: E402
from mechhw.design.fit import curve_distance  # noqa: E402
from mechhw.files.target import load_target  # noqa: E402
from mechhw.ui.window import SLIDER_STEPS, MainWindow  # noqa: E402
from tests.fakes.load import load_factor  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FOURBAR = ROOT / "configs" / "examples" / "fourbar.toml"
TARGET = ROOT / "mechhw" / "examples" / "target_curve.csv"
CRANK = 12.0  # mm, crank A-B of the four-bar


def ms(idle_ms: int) -> int:
    """A wait's timeout: the idle figure (ms) times how loaded the machine is now. The workers
    and the simulated servo run in real time; only how long a test may wait scales, never what
    it asserts."""
    return int(idle_ms * load_factor())


@pytest.fixture
def win(qtbot, tmp_path):
    w = MainWindow(settings=QSettings(str(tmp_path / "gui.ini"), QSettings.IniFormat))
    qtbot.addWidget(w)
    w.resize(1440, 900)
    w.show()
    qtbot.waitExposed(w)
    yield w
    w.close()


def send_mouse(widget, kind, xy, button=Qt.LeftButton):
    buttons = Qt.NoButton if kind == QEvent.MouseButtonRelease else button
    ev = QMouseEvent(kind, QPointF(*xy), widget.mapToGlobal(QPointF(*xy)), button if kind != QEvent.MouseMove else Qt.NoButton,
                     buttons, Qt.NoModifier)
    QApplication.sendEvent(widget, ev)


def drag(widget, pts):
    send_mouse(widget, QEvent.MouseButtonPress, pts[0])
    for p in pts[1:]:
        send_mouse(widget, QEvent.MouseMove, p)
    send_mouse(widget, QEvent.MouseButtonRelease, pts[-1])


def screen_of(view, xy):
    """World mm -> screen px, computed here from the view's scale and centre (y up)."""
    xy = np.asarray(xy, float)
    return np.stack([view.width() / 2 + (xy[:, 0] - view.centre[0]) * view.scale,
                     view.height() / 2 - (xy[:, 1] - view.centre[1]) * view.scale], -1)


def crank_B(phase):
    return CRANK * np.array([np.cos(2 * np.pi * phase), np.sin(2 * np.pi * phase)])


def test_open_scrub_play_pause_zoom_pan(win, qtbot):
    assert win.open_file(FOURBAR)
    s = win.document.scene
    assert win.recent_files() == [str(FOURBAR.resolve())]
    win.slider.setValue(SLIDER_STEPS // 8)  # phase 0.125
    assert win.document.phase == pytest.approx(0.125)
    B = s.at(win.view.phase)[s.point_names.index("crank.B")]
    assert np.allclose(B, crank_B(0.125), atol=1e-3)
    # play advances the phase by speed x frame time per tick; pause holds it
    win.speed.setValue(0.5)
    p0 = win.document.phase
    win.tick()
    assert win.document.phase == pytest.approx(p0 + 0.5 * 0.030)
    win.play_btn.click()
    qtbot.waitUntil(lambda: win.document.phase > p0 + 0.05, timeout=ms(5000))
    win.play_btn.click()
    assert not win.timer.isActive() and win.play_btn.text() == "Play"
    held = win.document.phase
    qtbot.wait(100)
    assert win.document.phase == held
    # wheel zoom keeps the world point under the cursor; a drag pans by pixels / scale
    v = win.view
    cursor = (200.0, 150.0)
    before = v.to_world(cursor)
    s0 = v.scale
    ev = QWheelEvent(QPointF(*cursor), v.mapToGlobal(QPointF(*cursor)), QPointF(0, 0).toPoint(),
                     QPointF(0, 240).toPoint(), Qt.NoButton, Qt.NoModifier, Qt.NoScrollPhase, False)
    QApplication.sendEvent(v, ev)
    assert v.scale == pytest.approx(s0 * 1.15**2)
    assert np.allclose(v.to_world(cursor), before, atol=1e-9)
    c0 = v.centre.copy()
    drag(v, [(300.0, 300.0), (340.0, 310.0), (400.0, 330.0)])
    assert np.allclose(v.centre, c0 + np.array([-100.0, 30.0]) / v.scale, atol=1e-9)


def test_bad_file_is_shown_and_keeps_the_design(win, tmp_path):
    assert win.open_file(FOURBAR)
    bad = tmp_path / "bad.toml"
    bad.write_text('format = 1\nname = "x"\nunits = "mm"\n[[components]]\nname = 3\n')
    assert not win.open_file(bad)
    assert "bad.toml" in win.banner.text() and win.banner.isVisibleTo(win)
    assert win.document.scene.name == "fourbar"


def test_pick_sketch_gallery_optimize_keep_undo(win, qtbot):
    assert win.open_file(FOURBAR)
    v, panel = win.view, win.sketch
    v.fit()
    # pick the coupler point P by clicking on its screen position
    panel.pick_btn.click()
    P = v.scene.at(v.phase)[v.scene.point_names.index("coupler.P")]
    send_mouse(v, QEvent.MouseButtonPress, tuple(screen_of(v, P[None])[0] + [3.0, -2.0]))
    assert win.document.actuation == "coupler.P"
    # sketch the example curve with the mouse
    target = load_target(TARGET).points
    v.centre, v.scale = target.mean(0), 6.0
    pts = screen_of(v, target)
    panel.sketch_btn.click()
    with qtbot.waitSignal(v.sketched, timeout=ms(2000)):
        drag(v, [tuple(p) for p in pts])
    sketched = win.document.target
    step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert step.min() >= 2.0  # every point is kept
    assert np.allclose(sketched, target, atol=1e-9)
    # the gallery fills by itself (database query on a worker), one match per type
    qtbot.waitUntil(lambda: panel.gallery.count() > 0 and not panel.running, timeout=ms(30000))
    types = [m.type for m in panel.matches]
    assert len(types) == panel.gallery.count() and len(set(types)) == len(types)
    # optimize the first match with a small budget
    panel.budget.setValue(1.0)
    panel.gallery.setCurrentRow(0)
    panel.optimize_btn.click()
    assert panel.running and panel.cancel_btn.isEnabled()
    qtbot.waitUntil(lambda: not panel.running, timeout=ms(40000))
    prop = panel.proposal
    assert prop is not None and panel.progress.value() == 1000
    # independent check: re-simulate the placed assembly; its marker traces the result
    tr = mechhw.simulate(prop.assembly, steps=720)
    d = curve_distance(target, tr.marker(prop.marker)[:, :2])
    assert np.sqrt((d**2).mean()) <= prop.result.rms0 + 1e-6
    assert np.sqrt((d**2).mean()) == pytest.approx(prop.result.rms, rel=0.05, abs=0.02)
    old = win.document.scene
    panel.keep_btn.click()
    assert win.document.scene is prop.scene and v.scene is prop.scene
    win.undo_action.trigger()
    assert win.document.scene is old and v.scene is old
    win.redo_action.trigger()
    assert win.document.scene is prop.scene
    win.undo_action.trigger()  # keep
    win.undo_action.trigger()  # sketch
    assert win.document.target is None and v.target is None
    # the picked point's own path as the target: the four-bar's coupler point P
    panel.path_btn.click()
    P_path = mechhw.simulate(mechhw.load_assembly(FOURBAR), steps=360).marker("P")[::5, :2]
    assert np.allclose(win.document.target, P_path, atol=1e-9)
    qtbot.waitUntil(lambda: not panel.running, timeout=ms(30000))
    win.undo_action.trigger()  # the path target
    win.undo_action.trigger()  # pick
    assert win.document.actuation is None and win.document.target is None


def test_cancel_stops_the_optimization(win, qtbot):
    assert win.open_file(FOURBAR)
    panel = win.sketch
    win.document.set_target(load_target(TARGET).points)
    qtbot.waitUntil(lambda: panel.gallery.count() > 0 and not panel.running, timeout=ms(30000))
    panel.budget.setValue(120.0)
    panel.optimize_btn.click()
    with qtbot.waitSignal(panel._worker.progress, timeout=ms(30000)):
        pass
    panel.cancel_btn.click()
    qtbot.waitUntil(lambda: not panel.running, timeout=ms(30000))
    r = panel.proposal.result
    assert r.message == "cancelled" and r.seconds < panel.budget.value()  # stopped by the cancel, not its budget
    assert r.rms <= r.rms0 + 1e-9  # the best point so far, never worse than the start


def test_hardware_view_follows_the_measured_phase(win, qtbot):
    assert win.open_file(FOURBAR)
    hw = win.hardware
    win.show_tab("hardware")
    assert hw.device.currentText() == "sim-xm430.toml"
    hw.connect_btn.click()
    qtbot.waitUntil(lambda: hw.session is not None or bool(hw.error.text()), timeout=ms(20000))
    assert hw.session is not None, hw.error.text()
    hw.rpm.setValue(30.0)
    hw.cycles.setValue(0.5)
    hw.run_btn.click()
    qtbot.waitUntil(lambda: not hw.running, timeout=ms(20000))
    assert not hw.error.text(), hw.error.text()
    assert len(hw.samples) > 20
    t, phase, vel, torque = hw.samples[-1]
    assert phase == pytest.approx(0.5, abs=0.05)
    u = win.document.scene.phase_of_crank(phase)
    assert win.view.phase == pytest.approx(u, abs=1e-12) and win.document.phase == win.view.phase
    s = win.view.scene
    B = s.at(win.view.phase)[s.point_names.index("crank.B")]
    assert np.allclose(B, crank_B(phase), atol=2e-3)  # the drawn crank is at the measured angle
    assert len(hw.plot.measured) == len(hw.samples) == len(hw.plot.predicted)
    assert np.isfinite([m for _, m in hw.plot.measured]).all()
    hw.disconnect_btn.click()
    assert hw.session is None


def test_estop_shortcut_ends_a_run(win, qtbot):
    assert win.open_file(FOURBAR)
    hw = win.hardware
    hw.connect_device()
    qtbot.waitUntil(lambda: hw.session is not None or bool(hw.error.text()), timeout=ms(20000))
    hw.rpm.setValue(30.0)
    hw.cycles.setValue(20.0)
    hw.run()
    qtbot.waitUntil(lambda: len(hw.samples) > 5, timeout=ms(10000))
    qtbot.keyClick(win, Qt.Key_E, Qt.ControlModifier)
    assert "E-STOP" in hw.live.text()
    qtbot.waitUntil(lambda: not hw.running, timeout=ms(10000))
    assert hw.samples[-1][1] < 2.0  # stopped long before the 20 revolutions


def test_connection_errors_are_shown(win, qtbot, tmp_path):
    assert win.open_file(FOURBAR)
    hw = win.hardware
    bad = tmp_path / "nope.toml"
    bad.write_text((ROOT / "configs" / "devices" / "sim-xm430.toml").read_text()
                   .replace('port = "sim"', 'port = "/dev/mechhw-no-such-port"'))
    hw.device.addItem(bad.name, str(bad))
    hw.device.setCurrentIndex(hw.device.count() - 1)
    hw.connect_btn.click()
    qtbot.waitUntil(lambda: bool(hw.error.text()), timeout=ms(20000))
    assert "mechhw-no-such-port" in hw.error.text()
    assert hw.session is None and hw.connect_btn.isEnabled()


def test_timing_profile_drag_and_pair(win, qtbot):
    g = win.gears
    ed = g.editor
    a0, b0 = (x.copy() for x in win.document.profile)
    x, y = ed.to_screen(a0[1], b0[1])
    drag(ed, [(float(x), float(y)), (float(x) + 5, float(y) - 5), (float(x) + 10, float(y) - 12)])
    x0, y0, s = ed._box()
    a1, b1 = win.document.profile
    assert a1[1] == pytest.approx((x + 10 - x0) / s) and b1[1] == pytest.approx(1 - (y - 12 - y0) / s)
    pair = g.pair_view.pair[0]
    u = np.linspace(0, 1, 50, endpoint=False)
    r1, r2 = pair.radii(u)
    h = 1e-6
    slope = (pair.profile(u + h) - pair.profile(u - h)) / (2 * h)
    assert np.allclose(r1 + r2, g.distance.value()) and np.allclose(r1 / r2, slope, rtol=1e-5)
    win.undo_action.trigger()  # one drag is one undo step
    assert np.array_equal(win.document.profile[1], b0) and np.array_equal(win.document.profile[0], a0)
    win.document.set_profile([0.3, 0.4], [0.6, 0.5])  # decreasing: no pair
    assert not ed.valid and g.pair_view.pair is None and "increase" in g.info.text()


def png_size(path) -> tuple[int, int]:
    head = Path(path).read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def test_screenshot_command(tmp_path, qtbot):
    from mechhw.cli import main

    out = tmp_path / "shot.png"
    assert main(["gui", str(FOURBAR), "--screenshot", str(out), "--size", "1280x800"]) == 0
    w, h = png_size(out)
    assert (w, h) == (1280, 800)
    missing = tmp_path / "none.png"
    assert main(["gui", str(tmp_path / "missing.toml"), "--screenshot", str(missing)]) == 2
    assert not missing.exists()
    assert main(["gui", str(FOURBAR), "--screenshot", str(missing), "--size", "640x480"]) == 2
    assert not missing.exists()


FROGGY = ROOT / "configs" / "characters" / "froggy.toml"


def test_character_pick_and_sketch_replace_an_actuation_curve(win, qtbot):
    assert win.open_file(FROGGY)
    doc, v = win.document, win.view
    assert doc.scene is None and doc.character is not None and v.character is not None
    toe = doc.character.part("shin_b").points["toe"][:2]
    v.fit()
    win.sketch.pick_btn.click()
    send_mouse(v, QEvent.MouseButtonPress, tuple(screen_of(v, np.asarray(toe)[None])[0] + [2.0, 2.0]))
    assert doc.actuation == "shin_b.toe"
    old = [a.curve.copy() for a in doc.character.actuations]
    ring = np.asarray(toe) + 20.0 * np.stack([np.cos(np.linspace(0, 2 * np.pi, 40, endpoint=False)),
                                              np.sin(np.linspace(0, 2 * np.pi, 40, endpoint=False))], -1)
    win.sketch.sketch_btn.click()
    drag(v, [tuple(p) for p in screen_of(v, ring)])
    new = {f"{a.marker.component}.{a.marker.point}": a.curve for a in doc.character.actuations}
    assert np.allclose(new["shin_b.toe"], ring, atol=1e-9)
    assert np.allclose(doc.target, ring, atol=1e-9)
    others = [a for a in doc.character.actuations if a.marker.point != "toe" or a.marker.component != "shin_b"]
    assert all(np.array_equal(a.curve, old[doc.character.actuations.index(a)]) for a in others)
    win.undo_action.trigger()  # one step: the curve and the sketch together
    assert all(np.array_equal(a.curve, c) for a, c in zip(doc.character.actuations, old))
    assert doc.target is None
    qtbot.waitUntil(lambda: not win.sketch.running, timeout=ms(30000))  # the gallery started by the sketch


def test_layering_colours_the_view(win, qtbot):
    pytest.importorskip("shapely")
    pytest.importorskip("pysat")
    assert win.open_file(FOURBAR)
    panel = win.layers
    panel.run_btn.click()
    qtbot.waitUntil(lambda: panel.layers is not None or "Failed" in panel.status.text(), timeout=ms(20000))
    L = panel.layers
    s = win.document.scene
    ix = {n: i for i, n in enumerate(s.comp_names)}
    layer = {n: L.layer[ix[n]] for n in ("crank", "coupler", "rocker")}
    # links that share a pin overlap around it, so they need different layers; the
    # three moving links form a path (crank-coupler-rocker): two layers are enough
    assert layer["crank"] != layer["coupler"] and layer["coupler"] != layer["rocker"]
    assert L.result.count == 2 and panel.list.count() == 2
    assert win.view.layer_colours[ix["crank"]] != win.view.layer_colours[ix["coupler"]]
    panel.show_box.setChecked(False)
    assert win.view.layer_colours is None


def test_metric_training_loop(win, qtbot, tmp_path):
    from mechhw.cli import main
    from mechhw.design.metric import CLASSES
    from mechhw.files.metric import load_metric, load_pairs

    m = win.metric_panel
    win.show_tab("metric")
    doc = win.document

    def click(tile):
        send_mouse(tile, QEvent.MouseButtonPress, (20.0, 20.0))

    click(m.tiles[0])
    click(m.tiles[0])  # a second click deselects
    assert m.selected() == []
    for labels in ((0, 1, True), (2, 3, False), (4, 5, False)):
        click(m.tiles[labels[0]])
        click(m.tiles[labels[1]])
        (m.similar_btn if labels[2] else m.different_btn).click()
    assert len(doc.pairs) == 3 and doc.pairs.similar.tolist() == [True, False, False]
    assert m.trained is not None and m.trained.version == 2  # trained at the 2nd label, re-solved at the 3rd
    # constraint (8): every "different" pair at least gamma apart under the trained weights
    d = jobs_distances(m.trained, doc.pairs)
    assert np.all(d[~doc.pairs.similar] >= m.trained.gamma * (1 - 1e-6))
    m.show_pairs()
    assert all(r.isVisibleTo(m) for r in m.rows)
    for r in m.rows:
        cls = r.label.text().split("</b>")[0].rsplit(">", 1)[1]
        assert cls in CLASSES
    m.rows[1].yes.click()  # flag as similar: one more pair, the metric re-solved
    assert len(doc.pairs) == 4 and doc.pairs.similar[-1] and m.trained.version == 3
    win.undo_action.trigger()
    assert len(doc.pairs) == 3
    files = m.save(tmp_path / "metric.json")
    assert np.array_equal(load_metric(files[0]).weights, m.trained.weights)
    assert len(load_pairs(files[1])) == 3
    assert main(["metric", "train", str(files[1]), "--out", str(tmp_path / "again.json")]) == 0


def jobs_distances(metric, pairs):
    from mechhw.design.metric import pair_terms

    return np.sqrt(pair_terms(pairs, metric.n_samples) @ metric.weights)


def test_hardware_timing_schedule_follows_the_profile(win, qtbot):
    assert win.open_file(FOURBAR)
    hw = win.hardware
    win.document.set_profile([0.25, 0.5, 0.75], [0.15, 0.5, 0.85])
    hw.connect_device()
    qtbot.waitUntil(lambda: hw.session is not None or bool(hw.error.text()), timeout=ms(20000))
    assert hw.session is not None, hw.error.text()
    # the planned crank phase is f(u) of the input phase u (closed form from the samples'
    # spline is the profile itself: check it at the samples, where f is given)
    sched = hw.session.schedule(30.0, 1.0, "timing", win.document.profile)
    base = hw.session.schedule(30.0, 1.0, "constant")
    assert np.allclose(sched.time_s, base.time_s)
    for a, b in zip(*win.document.profile):
        k = np.argmin(np.abs(base.phase - a))
        assert np.interp(base.phase[k], base.phase, sched.phase) == pytest.approx(b, abs=2e-3)
    hw.kind.setCurrentText("timing")
    hw.cycles.setValue(0.3)
    hw.run()
    qtbot.waitUntil(lambda: not hw.running, timeout=ms(20000))
    assert not hw.error.text(), hw.error.text()
    end = hw.session.schedule(30.0, 0.3, "timing", win.document.profile).phase[-1]
    assert 0.15 < end < 0.25  # f(0.3) lies between the samples f(0.25) = 0.15 and f(0.5) = 0.5, near 0.2
    assert hw.samples[-1][1] == pytest.approx(end, abs=0.02)  # the motor ended where the timing puts it


def test_support_walls_choice_and_unsupported_shafts(win, qtbot):
    import itertools

    pytest.importorskip("shapely")
    assert win.open_file(FOURBAR)
    panel = win.layers
    panel.run()
    qtbot.waitUntil(lambda: panel.layers is not None or "Failed" in panel.status.text(), timeout=ms(20000))
    L = panel.layers
    reach = L.plan.reach
    m = L.result.count
    # one row per wall slot of the stack: below it, between each two layers, above it
    assert set(reach) and panel.walls.count() == len(L.slots) == m + 1
    assert "slot" in panel.walls.item(0).text() and "below the stack" in panel.walls.item(0).text()
    assert list(win.document.walls) == L.plan.walls
    # the proposal is a smallest cover of the shafts any slot holds (brute force over the reach table)
    need = {s for s, r in reach.items() if r}
    fewest = next(k for k in range(m + 2) if any(all(set(r) & set(c) for s, r in reach.items() if s in need)
                                                 for c in itertools.combinations(range(m + 1), k)))
    assert len(L.plan.walls) == fewest and all(set(reach[s]) & set(L.plan.walls) for s in need)
    # and it is what `mechhw build` would choose for this layering: the build's wall planner on a
    # fresh simulation of the same file (pins: the model's and the sliders', as build passes them)
    from mechhw.design import layering, solver
    from mechhw.design.assembly import PointOnLine
    from mechhw.design.outlines import component_outlines
    from mechhw.design.printing import DEFAULT_PROFILE
    from mechhw.files import load_assembly
    from mechhw.jobs.build_supports import design_walls, swept_parts

    asm = load_assembly(FOURBAR)
    tr = solver.simulate(asm, steps=360)
    md = tr.model
    outl = component_outlines(md, 6.0)
    pins = [tuple(md.point_names[a].split(".", 1)) + tuple(md.point_names[b].split(".", 1))
            for a, b in zip(md.pin_a, md.pin_b)]
    pins += [(c.a.component, c.a.point, c.b.component, c.b.point) for c in asm.connections
             if isinstance(c, PointOnLine)]
    col = layering.collision_sets(tr, outl, clearance=0.5, pins=pins)
    layers = {md.comp_names[c]: v for c, v in L.layer.items()}
    wp = design_walls(col, swept_parts(col, tr, outl), asm, tr, pins, layers, {n: 3.0 for n in layers},
                      DEFAULT_PROFILE, 0.5)
    assert wp.plan.walls == list(win.document.walls) and wp.plan.reach == reach
    # untick every wall: every shaft is unsupported; tick one slot: exactly the shafts whose
    # slots contain it are supported (brute force over the reach table)
    for k in list(win.document.walls):
        panel.walls.item(k).setCheckState(Qt.Unchecked)
    assert win.document.walls == () and "unsupported" in panel.shafts.text()
    k = max(range(len(L.slots)), key=lambda s: sum(s in r for r in reach.values()))
    panel.walls.item(k).setCheckState(Qt.Checked)
    on, off = L.supports([k])
    assert set(on) == {s for s, r in reach.items() if k in r} and set(off) == set(reach) - set(on)
    for s in off:
        assert s in panel.shafts.text().split("unsupported:")[1]
    win.undo_action.trigger()
    assert win.document.walls == ()
    assert panel.walls.item(k).checkState() == Qt.Unchecked


def test_gear_train_by_clicks(win, qtbot):
    from fractions import Fraction

    assert win.open_file(ROOT / "configs" / "examples" / "geared_fivebar.toml")
    g, v, doc = win.gears, win.view, win.document
    win.show_tab("gears")
    v.fit()
    g.place_btn.click()
    where = np.array([-45.0, -35.0])
    send_mouse(v, QEvent.MouseButtonPress, tuple(screen_of(v, where[None])[0]))
    assert np.allclose(doc.train_input, where, atol=1e-9)
    g.connect_btn.click()
    send_mouse(v, QEvent.MouseButtonPress, tuple(screen_of(v, where[None])[0] + 3.0))  # the input gear
    g1 = next(x for x in g._scene_gears if x["name"] == "gear1")
    send_mouse(v, QEvent.MouseButtonPress, tuple(screen_of(v, g1["center"][None, :2])[0] + [5.0, 0.0]))
    assert doc.gear_pairs == (("input", "gear1"),)
    gears = {x["name"]: x for x in g.train}
    idlers = [x for x in g.train if x["role"] == "idler"]
    # input and gear1 turn the same way (+1): an odd number of idlers between them
    assert len(idlers) % 2 == 1
    chain = ["input"] + [x["name"] for x in idlers] + ["gear1"]
    for a, b in zip(chain, chain[1:]):  # each meshing pair: centres r_a + r_b apart, omega_b = -omega_a r_a / r_b
        ga, gb = gears[a], gears[b]
        d = np.hypot(*(np.subtract(ga["center"], gb["center"])[:2]))
        assert d == pytest.approx(ga["radius"] + gb["radius"], abs=1e-6)
        assert Fraction(gb["omega"]) == -Fraction(ga["omega"]) * Fraction(ga["teeth"], gb["teeth"])
    assert len(v.gears) == len(g.train)
    win.undo_action.trigger()
    assert doc.gear_pairs == () and not any(x["role"] == "idler" for x in g.train)
