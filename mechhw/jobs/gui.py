"""`mechhw gui`: the interactive designer's calls into the library, and its entry point.

Everything the windows under ``mechhw.ui`` need from the library goes through here (no Qt
in this module until :func:`run`): a loaded design as drawable arrays (:class:`Scene`), the
gallery of database matches for a sketched curve, the optimization of one match, a timing
profile's non-circular pair, the hardware session that turns the crank, and the files the
GUI reads and writes. Lengths mm, phases in input revolutions, torques N m.
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path
from typing import Callable

import numpy as np

from mechhw.design.assembly import Assembly
from mechhw.errors import InputError

__all__ = ["gear_train", "scene_gears", "CharacterDrawing", "HardwareSession", "Layers", "empty_pairs", "layer_scene", "pair_distances",
           "save_metric_files", "train_pairs", "training_curves", "Proposal", "Scene", "character_drawing", "design_character",
           "device_files", "file_kind", "gallery", "load_design", "load_scene", "optimize_match", "profile_pair", "run",
           "save_design", "save_profile", "scene_from_assembly", "with_curve", "write_png"]

STEPS = 360  # phases per cycle of a scene
DEFAULT_DEVICE = "sim-xm430.toml"


# ----- a design as drawable arrays -------------------------------------------------------------------
@dataclasses.dataclass
class Scene:
    """A simulated assembly ready to draw.

    phases (T,) rev; points (T, P, 2) world xy mm of every referenced point
    (``point_names`` "comp.point", component ``point_comp`` (P,)); markers (T, M, 2) mm;
    fixed: indices of fixed components; ratio: crank revolutions per input revolution.
    """

    name: str
    assembly: Assembly
    traj: object  # solver.Trajectory
    phases: np.ndarray
    points: np.ndarray
    point_comp: np.ndarray
    point_names: list[str]
    comp_names: list[str]
    marker_names: list[str]
    markers: np.ndarray
    fixed: frozenset
    ratio: float = 1.0
    source: Path | None = None

    def index(self, phase: float) -> int:
        """The sample index nearest input phase ``phase`` (rev, any real)."""
        T = len(self.phases)
        return int(np.rint((phase % 1.0) * T)) % T

    def at(self, phase: float) -> np.ndarray:
        """World xy (P, 2) mm of every point at ``phase`` rev, linear between samples."""
        T = len(self.phases)
        x = (phase % 1.0) * T
        k = int(np.floor(x)) % T
        w = x - np.floor(x)
        return (1 - w) * self.points[k] + w * self.points[(k + 1) % T]

    def phase_of_crank(self, crank_rev: float) -> float:
        """Input phase (rev, [0, 1)) of a measured crank phase (crank rev, unwrapped)."""
        return float((crank_rev / self.ratio) % 1.0)

    def bounds(self) -> np.ndarray:
        """(xmin, ymin, xmax, ymax) mm of every point over the cycle."""
        xy = self.points.reshape(-1, 2)
        return np.concatenate([xy.min(0), xy.max(0)])

    def trace(self, point: str) -> np.ndarray:
        """World xy (T, 2) mm of referenced point ``point`` ("comp.point") over the cycle."""
        return self.points[:, self.point_names.index(point)]


def scene_from_assembly(asm: Assembly, source=None, steps: int = STEPS) -> Scene:
    """Simulate ``asm`` over one cycle of ``steps`` phases into a :class:`Scene`
    (AssemblyError with the diagnosis when it cannot move)."""
    from mechhw.design.solver import simulate
    from mechhw.design.sweep import model_points

    tr = simulate(asm, None, steps=steps)
    m = tr.model
    pts = model_points(m, tr.states[None], m.params.take([0]))[0][..., :2]
    ratio = abs(float(m.params.drv_ratio[0, 0])) if m.params.drv_ratio.size else 1.0
    return Scene(asm.name or "design", asm, tr, np.asarray(tr.phases, float), pts, m.point_comp.copy(),
                 list(m.point_names), list(m.comp_names), list(m.marker_names), tr.markers[..., :2].copy(),
                 frozenset(int(i) for i in m.fixed_comps), ratio or 1.0, Path(source) if source else None)


def load_scene(path, steps: int = STEPS) -> Scene:
    """Read an assembly / design TOML and simulate it (InputError names file and field)."""
    from mechhw.files.assembly import load_assembly

    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "", "no such file")
    return scene_from_assembly(load_assembly(p), p, steps)


def file_kind(path) -> str:
    """"character" for a character TOML (``[[parts]]``), else "assembly" (InputError if unreadable)."""
    from mechhw.files.toml import read_toml

    data = read_toml(path)
    return "character" if "parts" in data and "components" not in data else "assembly"


def load_design(path, steps: int = STEPS):
    """A Scene for an assembly / design TOML, or a Character for a character TOML."""
    if file_kind(path) == "character":
        from mechhw.files.character import load_character

        return load_character(path)
    return load_scene(path, steps)


@dataclasses.dataclass
class CharacterDrawing:
    """A character at its drawn pose: part outlines (n_i, 2) mm, pins (k, 2), the input axis
    (2,), and per actuation (name, "part.point" of its marker, marker (2,), curve (m, 2))."""

    name: str
    parts: list  # (name, outline, is_body)
    points: dict  # "part.point" -> (2,) mm
    pins: np.ndarray
    input: np.ndarray
    actuations: list

    def bounds(self) -> np.ndarray:
        xy = np.concatenate([o for _, o, _ in self.parts] + [c for *_, c in self.actuations] + [self.input[None]])
        return np.concatenate([xy.min(0), xy.max(0)])


def character_drawing(ch) -> CharacterDrawing:
    """What the view draws of a ``design.character.Character``."""
    pts = {f"{p.name}.{k}": np.asarray(v, float)[:2] for p in ch.parts for k, v in p.points.items()}
    pins = np.array([pts[f"{q.a.component}.{q.a.point}"] for q in ch.pins]).reshape(-1, 2)
    acts = []
    for a in ch.actuations:
        key = f"{a.marker.component}.{a.marker.point}"
        acts.append((a.name, key, pts[key], np.asarray(a.curve, float)))
    return CharacterDrawing(ch.name, [(p.name, np.asarray(p.outline, float), p.name == ch.body) for p in ch.parts],
                            pts, pins, np.asarray(ch.input, float)[:2], acts)


def with_curve(ch, marker: str, curve):
    """A copy of character ``ch`` whose actuation at ``marker`` ("part.point") follows
    ``curve`` (m, 2) mm (untimed); KeyError if no actuation has that marker."""
    acts = list(ch.actuations)
    for i, a in enumerate(acts):
        if f"{a.marker.component}.{a.marker.point}" == marker:
            acts[i] = dataclasses.replace(a, curve=np.asarray(curve, float), phases=None)
            return dataclasses.replace(ch, actuations=acts)
    raise KeyError(marker)


def design_character(ch, progress: Callable[[float, str], None] | None = None, cancel=None) -> Scene:
    """Design the whole character (``drivetrain.design``: a mechanism per actuation, one gear
    train to the input) and simulate the one assembly. ``cancel`` is not honoured yet:
    the design runs to its end."""
    from mechhw.design.drivetrain import design

    say = None if progress is None else (lambda done, total, msg: progress(done / max(total, 1), msg))
    des = design(ch, database(), progress=say)
    des.assembly.name = des.assembly.name or ch.name
    return scene_from_assembly(des.assembly)


def save_design(asm: Assembly, path) -> Path:
    """Write the design as the assembly TOML the CLI reads (atomically)."""
    from mechhw.files.assembly import write_assembly

    write_assembly(asm, path)
    return Path(path)


def device_files(root=None) -> list[Path]:
    """Device files under ``configs/devices`` of the checkout (or ``root``), the simulated
    servo first."""
    d = Path(root) if root else Path(__file__).resolve().parents[2] / "configs" / "devices"
    files = sorted(d.glob("*.toml")) if d.is_dir() else []
    return sorted(files, key=lambda p: (p.name != DEFAULT_DEVICE, p.name))


# ----- sketch -> gallery -> optimize --------------------------------------------------------------------
_DB = {}
_DB_LOCK = threading.Lock()


def database():
    """The motion database (the user's, else the shipped one), loaded once per process."""
    with _DB_LOCK:
        if "db" not in _DB:
            from mechhw.files.database import default_database

            _DB["db"] = default_database()
        return _DB["db"]


def gallery(points, k: int = 6, types=None, db=None) -> list:
    """The k best database matches (distinct types) of a sketched closed curve (m, 2) mm, best
    first: ``database.Match`` with ``curve`` (n, 2) the match's traced curve placed on the sketch."""
    from mechhw.design import database as dbq
    from mechhw.design import synthesis  # noqa: F401  (imported on the gallery's worker: the
    # optimization that follows then starts without holding the GIL for its imports)

    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 8:
        raise InputError("<sketch>", "points", f"a sketch needs at least 8 points, got {len(pts)}")
    return dbq.query(db if db is not None else database(), pts, k=k, types=types, per_type=1)


@dataclasses.dataclass
class Proposal:
    """An optimized match: the placed assembly, its scene, and errors (mm) before and after."""

    type: str
    assembly: Assembly
    scene: Scene
    result: object  # synthesis.OptimizeResult
    marker: str

    @property
    def curve(self) -> np.ndarray:
        """The result's traced curve (n, 2) mm, placed."""
        return np.asarray(self.result.curve)[:, :2]

    def summary(self) -> str:
        r = self.result
        tail = " (cancelled)" if r.message == "cancelled" else ""
        return (f"{self.type}: rms {r.rms0:.3g} -> {r.rms:.3g} mm, max {r.max_error0:.3g} -> {r.max_error:.3g} mm "
                f"in {r.seconds:.1f} s, {r.evaluations} solves{tail}")


def optimize_match(match, target, time_limit: float = 5.0, maxiter: int = 60, outer: int = 2,
                   progress: Callable[[float, str], None] | None = None,
                   cancel: Callable[[], bool] | None = None) -> Proposal:
    """Optimize one gallery match onto the target (m, 2) mm (Eq. 2 with IFT gradients,
    Gauss-Newton) and simulate the placed result."""
    from mechhw.design import mechanisms as mech
    from mechhw.design.synthesis import optimize, param_type, place_assembly, type_problem

    mt = mech.get(match.type)
    build, feasible, lo, hi = type_problem(match.type)
    r = optimize(build, match.params, lo, hi, np.asarray(target, float), marker=mt.marker,
                 similarity=match.similarity, feasible=feasible, maxiter=maxiter, outer=outer, time_limit=time_limit,
                 method="trf", progress=progress, cancel=cancel, param_type=param_type(match.type))
    asm = place_assembly(mt.build(r.params), r.similarity, r.phase_shift)
    asm.name = f"synthesized_{match.type}"
    return Proposal(match.type, asm, scene_from_assembly(asm), r, mt.marker)


# ----- layering -------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Layers:
    """A layer per moving component of a scene: ``layer[comp index]``; the solver's Result;
    the colliding pairs (E, 2) of component indices it separated; the support walls (Sec. 6.3)
    as ``mechhw build`` plans them: ``slots`` the m + 1 wall slots of the layer stack by label
    (slot 0 below the stack, k between layers k-1 and k, m above it), ``plan`` the
    ``support.SupportPlan`` (``walls`` the smallest cover of the shafts, ``reach`` per shaft the
    slots that can hold it)."""

    layer: dict
    result: object  # layering.Result
    pairs: np.ndarray
    slots: list = dataclasses.field(default_factory=list)
    plan: object = None  # support.SupportPlan

    def supports(self, walls) -> tuple[dict, list]:
        """With walls in the slots ``walls``: (shaft -> the chosen slots that hold it, the shafts
        no chosen slot holds)."""
        chosen = set(int(k) for k in walls)
        on = {s: sorted(chosen & set(r)) for s, r in self.plan.reach.items()}
        return {s: w for s, w in on.items() if w}, sorted(s for s, w in on.items() if not w)

    def summary(self) -> str:
        r = self.result
        return (f"{r.count} layers, pin length {r.pin_length}{' (optimal)' if r.optimal else ''}, "
                f"{len(self.pairs)} colliding pairs, {r.seconds * 1e3:.0f} ms")


def _slot_labels(m: int) -> list[str]:
    """Labels of the m + 1 wall slots of an m-layer stack (as ``design_walls`` numbers them)."""
    if m <= 0:
        return []
    return ["below the stack"] + [f"between layers {k - 1} and {k}" for k in range(1, m)] + ["above the stack"]


def layer_scene(scene: Scene, width: float = 6.0, clearance: float = 0.5, thickness: float = 3.0,
                progress=None, cancel=None) -> Layers:
    """Collision sets of the scene's components over its cycle (links ``width`` mm wide,
    ``clearance`` mm apart), the fewest layers that separate them (paper Sec. 6.2), and the
    support walls of the layers (``thickness`` mm each) planned as ``mechhw build`` plans them
    (Sec. 6.3, ``jobs.build_supports.design_walls`` with the default print profile: the
    smallest cover of the ground shafts by wall slots). Needs shapely and python-sat."""
    from mechhw.design import layering, support
    from mechhw.design.outlines import component_outlines
    from mechhw.design.printing import DEFAULT_PROFILE
    from mechhw.jobs.build_supports import design_walls, layer_pins, swept_parts

    outlines = component_outlines(scene.traj.model, width)
    if progress:
        progress(0.3, "collision sets over the cycle")
    pins = layer_pins(scene.traj.model, scene.assembly)
    col = layering.collision_sets(scene.traj, outlines, clearance=clearance, pins=pins)
    if progress:
        progress(0.6, f"{len(col.pairs())} colliding pairs: solving the layers")
    res = layering.solve(col.instance())
    comp = [int(c) for c in col.comp]
    if progress:
        progress(0.8, f"{res.count} layers: support walls")
    layers = {n: int(v) for n, v in zip(col.names, res.layers)}
    if layers:
        swept = swept_parts(col, scene.traj, outlines, every=3)
        thick = {n: float(thickness) for n in col.names}
        plan = design_walls(col, swept, scene.assembly, scene.traj, pins, layers, thick, DEFAULT_PROFILE,
                            clearance).plan
    else:
        plan = support.SupportPlan([], [], {}, [], {})
    return Layers({c: int(v) for c, v in zip(comp, res.layers)}, res, np.array(comp, int)[col.pairs()].reshape(-1, 2),
                  _slot_labels(max(layers.values(), default=-1) + 1), plan)


# ----- metric training (paper Sec. 5.2) ------------------------------------------------------------------
def empty_pairs():
    """A PairSet with no curves and no labels (the start of the training loop)."""
    from mechhw.design.metric import PairSet

    return PairSet([], np.zeros((0, 2)), np.zeros((0, 2), int), np.zeros(0, bool), {"source": "mechhw gui"})


def training_curves(seed: int, k: int = 9):
    """k random synthetic curves for the loop: (list of (m, 2) mm, anchors (k, 2) mm)."""
    from mechhw.design.metric import random_curves

    curves, anchors, _ = random_curves(np.random.default_rng(seed), k)
    return curves, anchors


def pair_distances(metric, a: list, anchors_a, b: list, anchors_b) -> np.ndarray:
    """Metric distances (k,) between curves a[i] and b[i] (each (m, 2) mm, anchors (k, 2))."""
    from mechhw.design.metric import PairSet, pair_terms

    k = len(a)
    ps = PairSet(list(a) + list(b), np.vstack([anchors_a, anchors_b]).reshape(-1, 2),
                 np.column_stack([np.arange(k), k + np.arange(k)]), np.zeros(k, bool))
    return np.sqrt(pair_terms(ps, metric.n_samples) @ metric.weights)


def train_pairs(pairs, previous=None):
    """Solve (7)-(8) for the labelled pairs (``retrain`` of ``previous`` when given: version + 1);
    TrainingError when the labels admit no metric."""
    from mechhw.design import metric

    return metric.retrain(previous, pairs) if previous is not None else metric.train(pairs)


def save_metric_files(metric, pairs, path) -> list[Path]:
    """Write the metric JSON ``path`` (what ``mechhw db build --metric`` reads) and the labelled
    pairs next to it (``<stem>.pairs.json``, what ``mechhw metric train`` reads), all or nothing."""
    import json

    from mechhw.files.atomic import write_all
    from mechhw.files.metric import metric_to_json, pairs_text

    p = Path(path)
    return write_all({p: (json.dumps(metric_to_json(metric), indent=1) + "\n").encode(),
                      p.with_name(p.stem + ".pairs.json"): pairs_text(pairs).encode()})


# ----- timing profile -> non-circular pair ----------------------------------------------------------
def profile_pair(alpha1, alpha2, distance: float = 60.0, n: int = 360):
    """The non-circular pair of a timing profile's samples (rev): (pair, u (n,), pitch curve of
    gear 1 (n, 2), of gear 2 (n, 2)) in their body frames, mm. ProfileError when the samples
    do not make an increasing profile."""
    from mechhw.design.gears.noncircular import NoncircularPair, PhaseProfile

    pair = NoncircularPair(PhaseProfile(alpha1, alpha2), distance)
    u = np.arange(n) / n
    return pair, u, pair.pitch_curve(1, u), pair.pitch_curve(2, u)


# ----- gear train (paper Sec. 6.1) ----------------------------------------------------------------------
def scene_gears(scene: Scene) -> list[dict]:
    """The gears of a scene (components with points ``O`` and ``pitch``): name, centre (3,) mm
    in the world at phase 0, pitch radius mm, omega (Fraction, rev per input rev, read off
    the simulated rotation over the cycle)."""
    from fractions import Fraction

    from mechhw.design.mechanisms import gear_radii
    from mechhw.design.sweep import world_points

    T = len(scene.phases)
    comps = {c.name: c for c in scene.assembly.components}
    out = []
    for name, r in gear_radii(scene.assembly).items():
        i = scene.comp_names.index(name)
        centre = world_points(scene.traj.states[:1][None], [i], np.asarray(comps[name].points["O"], float)[None, None])
        alpha = scene.traj.states[:, i, 5]
        turns = (alpha[-1] - alpha[0]) / (2 * np.pi) * T / (T - 1)
        out.append({"name": name, "center": centre.reshape(3), "radius": float(r),
                    "omega": Fraction(float(turns)).limit_denominator(12)})
    return out


def gear_train(gears: list[dict], input_xy, pairs, module: float = 1.5, face_width: float = 5.0,
               input_radius: float = 15.0) -> list[dict]:
    """Connect gears pair by pair (paper Sec. 6.1, ``gears.train.GearTrain``): the scene's
    ``gears`` (``scene_gears``) at their radii, an ``input`` gear at ``input_xy`` (2,) mm (one
    revolution per input revolution, radius ``input_radius`` as a target) if given, then
    ``connect(a, b)`` for each pair in order. Returns every gear with its teeth as
    ``GearTrain.result`` dicts; GearTrainError names the pair and the binding constraint."""
    from mechhw.design.gears.train import GearTrain

    gt = GearTrain(module=module, face_width=face_width)
    for g in gears:
        gt.add_gear(g["name"], g["center"], g["omega"], radius=g["radius"])
    if input_xy is not None:
        z = float(gears[0]["center"][2]) if gears else 0.0
        gt.add_gear("input", [float(input_xy[0]), float(input_xy[1]), z], 1, target_radius=input_radius)
    for a, b in pairs:
        gt.connect(a, b)
    return gt.result()


def save_profile(alpha1, alpha2, path) -> Path:
    """Write the timing profile samples as the phase-profile CSV the CLI reads."""
    from mechhw.files.atomic import write_text
    from mechhw.files.profile import profile_csv

    return write_text(path, profile_csv(alpha1, alpha2))


# ----- hardware ------------------------------------------------------------------------------------------
class HardwareSession:
    """A device turning the scene's crank: connect, run at a speed, predicted torque, e-stop.

    ``design``: the design file, or None for the scene's assembly as it is; a simulated servo
    turns the MuJoCo world of either. Thread-safe as the
    driver is: ``run`` blocks (call it from a worker), ``emergency_stop`` from any thread.
    """

    def __init__(self, device, scene: Scene, design=None):
        from mechhw.design.schedule import Dynamics1D
        from mechhw.files.device import load_device_config

        self.cfg = load_device_config(device)
        self.scene = scene
        self.design = Path(design) if design else None
        self.dyn = Dynamics1D(scene.traj)
        self.driver = None

    def connect(self) -> None:
        """Open the device and power the motor (DeviceError / InputError on failure)."""
        from mechhw.jobs.drive import open_device

        self.driver = open_device(self.cfg, self.design if self.design is not None else self.scene.assembly)
        self.driver.enable()

    def schedule(self, rpm: float, cycles: float, kind: str = "constant", profile=None):
        """The run's schedule (``jobs.drive.plan``): ``kind`` constant or timing (``profile``
        (alpha1, alpha2) samples, rev) at ``rpm``, or torque-limited (fastest within the motor)."""
        from mechhw.design.gears.noncircular import PhaseProfile
        from mechhw.jobs.drive import plan

        prof = PhaseProfile(*profile) if profile is not None else None
        return plan(self.scene.traj, self.cfg, kind, rpm, cycles, prof)

    def run(self, rpm: float, cycles: float, on_sample: Callable[[float, object], None] | None = None,
            log=None, kind: str = "constant", profile=None) -> list:
        """Turn the crank ``cycles`` revolutions on the schedule :meth:`schedule` plans (with the
        device's acceleration); ``on_sample(t, Telemetry)`` per sample. Returns the samples."""
        from mechhw.errors import DeviceError

        if self.driver is None:
            raise DeviceError(self.cfg.name, "not connected")
        sched = self.schedule(rpm, cycles, kind, profile)
        return self.driver.run_schedule(sched, log, on_sample=on_sample)

    def predicted_torque(self, crank_phase, velocity_rps, accel_rps2=0.0) -> np.ndarray:
        """The simulation's crank torque (N m) at measured crank phases (rev) and speeds (rev/s)."""
        v = np.asarray(velocity_rps, float)
        return self.dyn.torque(np.asarray(crank_phase, float), v, np.broadcast_to(accel_rps2, v.shape))

    def steady_curve(self, rpm: float, n: int = 200):
        """The predicted torque over one crank cycle at constant ``rpm``: phases (n,) input rev
        and torques (n,) N m."""
        u = np.arange(n) / n
        return u, self.predicted_torque(u * self.scene.ratio, np.full(n, rpm / 60.0))

    def emergency_stop(self) -> None:
        if self.driver is not None:
            self.driver.emergency_stop()

    def stop(self) -> None:
        if self.driver is not None:
            self.driver.stop()

    def close(self) -> None:
        """Stop, unpower and release the device (safe to call twice)."""
        d, self.driver = self.driver, None
        if d is not None:
            d.close()


# ----- files the GUI writes; the entry point --------------------------------------------------------
def write_png(path, data: bytes) -> Path:
    """Write PNG bytes atomically."""
    from mechhw.files.atomic import write_bytes

    if not str(path).lower().endswith(".png"):
        raise InputError(str(path), "--screenshot", "the screenshot must be a .png file")
    return write_bytes(path, data)


def run(file=None, screenshot=None, size: tuple[int, int] = (1440, 900), tab: str | None = None,
        argv: list[str] | None = None) -> int:
    """Open the designer on ``file`` (an assembly or character TOML); with ``screenshot`` render the
    window at ``size`` (px, at least 1280 x 800) to that PNG and exit instead of showing it.
    ``tab``: the side panel to show (sketch, hardware, gears, layers, metric)."""
    import os

    if screenshot is not None:
        if not str(screenshot).lower().endswith(".png"):
            raise InputError(str(screenshot), "--screenshot", "the screenshot must be a .png file")
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
        if size[0] < 1280 or size[1] < 800:
            raise InputError("<command line>", "--size", f"at least 1280x800, got {size[0]}x{size[1]}")
    design = load_design(file) if file else None  # bad input fails here, before any window
    from mechhw.ui.app import application
    from mechhw.ui.window import MainWindow

    app = application(argv)
    win = MainWindow()
    if isinstance(design, Scene):
        win.document.open_scene(design)
    elif design is not None:
        win.document.open_character(design, file)
    if tab:
        win.show_tab(tab)
    win.resize(*size)
    if screenshot is not None:
        data = win.render_png(size)
        write_png(screenshot, data)
        win.close()
        return 0
    win.show()
    return int(app.exec())
