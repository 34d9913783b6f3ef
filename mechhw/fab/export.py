"""Write the parts: one STL per part, a 3MF of every part placed, motion.csv, layer outlines.

``write_fabrication`` writes the whole set or nothing (each file goes to a temporary name,
then all are renamed, by ``mechhw.files.atomic``). Meshes go through trimesh (STL binary, 3MF via trimesh's exporter,
which needs lxml).
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from mechhw.errors import FabricationError, require
from mechhw.fab import solids
from mechhw.fab.motion import motion_csv, placements
from mechhw.fab.parts import Part, PartSet
from mechhw.files.atomic import write_all


def to_trimesh(solid):
    """A trimesh.Trimesh (float64 vertices, mm) of a Manifold."""
    trimesh = require("trimesh", "fab")
    v, f = solids.mesh_arrays(solid)
    return trimesh.Trimesh(vertices=v, faces=f, process=True)


def file_stem(name: str) -> str:
    """A part name as a portable file name: ``pin:crank.B-coupler.B`` -> ``pin_crank.B-coupler.B``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "part"


def stl_bytes(part: Part, mesh=None) -> bytes:
    """Binary STL of a part in its print frame; FabricationError if the mesh is not watertight.

    mesh: the part's trimesh if already made (``to_trimesh(part.solid)``).
    """
    mesh = to_trimesh(part.solid) if mesh is None else mesh
    if not mesh.is_watertight or not mesh.volume > 0:
        raise FabricationError(f"part '{part.name}' is not a watertight solid (volume {mesh.volume:.3g} mm^3)")
    return mesh.export(file_type="stl")


def threemf_bytes(parts: PartSet, place: np.ndarray, meshes=None) -> bytes:
    """A 3MF of every part at the placements ``place`` (P, 4, 4) mm, one object per part name.

    meshes: the parts' trimeshes in order, if already made.
    """
    trimesh = require("trimesh", "fab")
    require("lxml", "fab")  # trimesh's 3MF writer needs it
    scene = trimesh.Scene()
    meshes = [to_trimesh(p.solid) for p in parts.parts] if meshes is None else meshes
    for part, mesh, M in zip(parts.parts, meshes, place):
        scene.add_geometry(mesh, node_name=part.name, geom_name=part.name, transform=M)
    return scene.export(file_type="3mf")


def fabrication_files(parts: PartSet, comp_names: list[str], phases: np.ndarray, states: np.ndarray,
                      out: Path) -> dict[Path, bytes]:
    """Every output file's bytes by path: parts/*.stl, assembly.3mf, motion.csv, layers.svg, layers.dxf.

    phases (T,) revolutions and states (T, N, 6) of a trajectory, components in ``comp_names``
    order; the 3MF and the laser-cut layers show phase index 0.
    """
    from mechhw.fab.layers2d import layers_dxf, layers_svg

    out = Path(out)
    place = placements(parts, comp_names, states)
    files: dict[Path, bytes] = {}
    stems = [file_stem(p.name) for p in parts.parts]
    if len(set(stems)) != len(stems):
        raise FabricationError("two parts map to the same STL file name; rename a component")
    meshes = [to_trimesh(p.solid) for p in parts.parts]
    for part, mesh, stem in zip(parts.parts, meshes, stems):
        files[out / "parts" / f"{stem}.stl"] = stl_bytes(part, mesh)
    files[out / "assembly.3mf"] = threemf_bytes(parts, place[0], meshes)
    files[out / "motion.csv"] = motion_csv(parts, phases, place).encode()
    files[out / "layers.svg"] = layers_svg(parts, place[0]).encode()
    files[out / "layers.dxf"] = layers_dxf(parts, place[0]).encode()
    return files


def write_fabrication(parts: PartSet, trajectory, out, steps: int = 72) -> list[Path]:
    """Write every fabrication file for ``trajectory`` resampled at ``steps`` phases; returns the paths.

    trajectory: a ``mechhw.design.solver.Trajectory`` whose phases are k / T; the motion is
    taken at every (T / steps)-th sample, so T must be a multiple of ``steps``.
    """
    T = len(trajectory.phases)
    if steps < 1 or T % steps:
        raise FabricationError(f"the trajectory has {T} phases; it needs a multiple of {steps}")
    k = np.arange(0, T, T // steps)
    files = fabrication_files(parts, list(trajectory.model.comp_names), trajectory.phases[k],
                              trajectory.states[k], Path(out))
    write_all(files)
    return list(files)


def load_3mf(data: bytes):
    """Read 3MF bytes back with trimesh: a Scene whose nodes are named by part."""
    trimesh = require("trimesh", "fab")
    return trimesh.load(io.BytesIO(data), file_type="3mf")
