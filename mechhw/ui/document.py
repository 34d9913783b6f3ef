"""The open design and every edit to it, each edit one QUndoCommand on the document's stack.

Edits: the sketched target curve (m, 2) mm, the picked actuation point ("comp.point"), the
design itself (keeping an optimized mechanism or a designed character), a character's
actuation curves, the timing profile samples (rev), the metric loop's labelled pairs, the support walls, the gear train's input and pairs.
The current phase (rev) is view state, not an edit. Opening a file starts a fresh history.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QUndoCommand, QUndoStack

from mechhw.jobs import gui as jobs

DEFAULT_PROFILE = (np.array([0.25, 0.5, 0.75]), np.array([0.2, 0.5, 0.8]))


class _Set(QUndoCommand):
    """Set one document field; undo restores the old value."""

    def __init__(self, doc: "Document", field: str, value, text: str, merge_id: int = -1):
        super().__init__(text)
        self.doc, self.field, self.new, self.old = doc, field, value, getattr(doc, field)
        self._id = merge_id

    def id(self) -> int:
        return self._id

    def mergeWith(self, other) -> bool:  # consecutive drags of one profile point: one step
        if other.id() != self._id or self._id < 0 or other.field != self.field:
            return False
        self.new = other.new
        return True

    def redo(self) -> None:
        self.doc._assign(self.field, self.new)

    def undo(self) -> None:
        self.doc._assign(self.field, self.old)


class Document(QObject):
    """The design being edited: a Scene, its file, the sketch, the actuation point, the profile."""

    sceneChanged = Signal()
    targetChanged = Signal()
    actuationChanged = Signal()
    profileChanged = Signal()
    phaseChanged = Signal(float)
    fileChanged = Signal()
    characterChanged = Signal()
    pairsChanged = Signal()
    wallsChanged = Signal()
    trainChanged = Signal()

    _SIGNALS = {"scene": "sceneChanged", "target": "targetChanged", "actuation": "actuationChanged",
                "profile": "profileChanged", "character": "characterChanged", "pairs": "pairsChanged",
                "walls": "wallsChanged", "train_input": "trainChanged", "gear_pairs": "trainChanged"}

    def __init__(self, parent=None):
        super().__init__(parent)
        self.undo = QUndoStack(self)
        self.scene = None
        self.character = None  # a design.character.Character, when a character file is open
        self.path: Path | None = None
        self.target: np.ndarray | None = None
        self.actuation: str | None = None
        self.profile = (DEFAULT_PROFILE[0].copy(), DEFAULT_PROFILE[1].copy())
        self.phase = 0.0
        self.pairs = jobs.empty_pairs()  # the metric training loop's labelled pairs
        self.walls: tuple = ()  # chosen support wall slots of the layer stack
        self.train_input: tuple | None = None  # (x, y) mm of the gear train's input gear
        self.gear_pairs: tuple = ()  # gear pairs connected in order ((a, b), ...)

    # ----- fields ---------------------------------------------------------------------------------------
    def _assign(self, field: str, value) -> None:
        setattr(self, field, value)
        getattr(self, self._SIGNALS[field]).emit()

    def set_phase(self, phase: float) -> None:
        """Show the design at input phase ``phase`` (rev); not an edit."""
        self.phase = float(phase) % 1.0
        self.phaseChanged.emit(self.phase)

    # ----- files ------------------------------------------------------------------------------------------
    def open_path(self, path) -> None:
        """Read an assembly (simulated) or a character file (raises InputError /
        AssemblyError, leaving the current design untouched)."""
        d = jobs.load_design(path)
        if isinstance(d, jobs.Scene):
            self.open_scene(d)
        else:
            self.open_character(d, path)

    def open_character(self, character, path=None) -> None:
        """Show a character at its drawn pose (new history); designing it gives the scene."""
        self.open_scene(None)
        self.character = character
        self.path = Path(path) if path else None
        self.characterChanged.emit()
        self.fileChanged.emit()

    @property
    def drawing(self):
        """The open character as a ``jobs.gui.CharacterDrawing``, or None."""
        return None if self.character is None else jobs.character_drawing(self.character)

    def open_scene(self, scene) -> None:
        """Show ``scene`` as a freshly opened design (new history)."""
        self.undo.clear()
        self.scene, self.target, self.actuation, self.character = scene, None, None, None
        self.train_input, self.gear_pairs = None, ()
        self.path = scene.source if scene is not None else None
        self.characterChanged.emit()
        self.sceneChanged.emit()
        self.targetChanged.emit()
        self.actuationChanged.emit()
        self.fileChanged.emit()
        self.set_phase(0.0)

    def save(self, path) -> Path:
        """Write the design as an assembly TOML; the file becomes the document's."""
        if self.scene is None:
            raise ValueError("no design to save")
        out = jobs.save_design(self.scene.assembly, path)
        self.path = out
        self.scene.source = out
        self.undo.setClean()
        self.fileChanged.emit()
        return out

    @property
    def saved_design(self) -> Path | None:
        """The design file when it holds exactly what is shown, else None."""
        if self.scene is None or self.path is None or not self.undo.isClean():
            return None
        return self.path if self.scene.source == self.path else None

    # ----- edits (undoable) ---------------------------------------------------------------------------------
    def set_target(self, pts) -> None:
        self.undo.push(_Set(self, "target", None if pts is None else np.array(pts, float), "sketch curve"))

    def set_actuation(self, point: str | None) -> None:
        self.undo.push(_Set(self, "actuation", point, f"pick {point}"))

    def keep(self, scene) -> None:
        """Replace the design by ``scene`` (an optimized mechanism)."""
        self.undo.push(_Set(self, "scene", scene, f"keep {scene.name}"))

    def set_actuation_curve(self, marker: str, pts) -> None:
        """A character's actuation at ``marker`` gets the curve ``pts`` (m, 2) mm, which is
        also the sketch target: one undo step."""
        new = jobs.with_curve(self.character, marker, pts)
        self.undo.beginMacro(f"sketch the curve of {marker}")
        self.undo.push(_Set(self, "character", new, "actuation curve"))
        self.set_target(pts)
        self.undo.endMacro()

    def set_train_input(self, xy) -> None:
        """Place the gear train's input gear at xy (2,) mm."""
        self.undo.push(_Set(self, "train_input", (float(xy[0]), float(xy[1])), "place the input gear"))

    def connect_gears(self, a: str, b: str) -> None:
        """Connect gear ``a`` to gear ``b`` (the next step of the gear train)."""
        self.undo.push(_Set(self, "gear_pairs", self.gear_pairs + ((a, b),), f"connect {a} to {b}"))

    def clear_train(self) -> None:
        self.undo.push(_Set(self, "gear_pairs", (), "clear the gear train"))

    def reset_walls(self, walls) -> None:
        """The proposed walls of a new layering (a derived default, not an edit)."""
        self._assign("walls", tuple(sorted(int(k) for k in walls)))

    def set_walls(self, walls) -> None:
        """The support wall slots chosen for the layer stack."""
        self.undo.push(_Set(self, "walls", tuple(sorted(int(k) for k in walls)), "choose support walls"))

    def set_pairs(self, pairs, text: str) -> None:
        """The labelled curve pairs of the metric training loop (a label added or dismissed)."""
        self.undo.push(_Set(self, "pairs", pairs, text))

    def set_profile(self, alpha1, alpha2, merge_id: int = -1) -> None:
        value = (np.array(alpha1, float), np.array(alpha2, float))
        self.undo.push(_Set(self, "profile", value, "edit timing profile", merge_id))
