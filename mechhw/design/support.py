"""Support structure (paper Sec. 6.3): voxel occupancy, walls, and which shafts reach them.

The mechanism's bounding box is cut into cubic voxels of side ``h`` mm. A voxel is
occupied by a component when the area it sweeps over the cycle (union of its outlines at
every sampled phase, grown by the between-samples pad) touches the voxel's square and its
z-extent overlaps the voxel's z-range. Support walls are z-slices of the grid (planes
parallel to the motion plane); a wall is the slice's free voxels. A support shaft (a pin
to the ground, along z) is connected to a wall when every voxel its disc covers, from its
own components' z-range to the wall's slice, is free of other components. Walls are
proposed automatically (greedy cover of the shafts) or given as a list of slices.

Occupancy is kept per component as a 2-D footprint (n, nx, ny) and a z-index range
(n, 2), which makes a column query a small numpy reduction. shapely is imported on first
use (extra ``sat``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.errors import require

EXTRA = "sat"  # shapely (the lead adds it to this extra, beside python-sat)


@dataclasses.dataclass
class Grid:
    """Voxel grid over the mechanism. ``origin`` (3,) mm of voxel (0, 0, 0)'s low corner;
    ``h`` mm; ``footprint`` (n, nx, ny) bool; ``zr`` (n, 2) int half-open slice range."""

    origin: np.ndarray
    h: float
    shape: tuple[int, int, int]
    footprint: np.ndarray
    zr: np.ndarray

    def occupied(self) -> np.ndarray:
        """(nx, ny, nz) bool: voxels any component sweeps (memory nx*ny*nz)."""
        iz = np.arange(self.shape[2])
        inz = (iz[None] >= self.zr[:, :1]) & (iz[None] < self.zr[:, 1:])  # (n, nz)
        return np.einsum("nxy,nz->xyz", self.footprint.astype(np.uint8), inz.astype(np.uint8)) > 0

    def slice_z(self, k: int) -> float:
        """z (mm) of the middle of slice k."""
        return float(self.origin[2] + (k + 0.5) * self.h)


@dataclasses.dataclass
class Shaft:
    """A support shaft: ``xy`` (2,) mm world, along z, of ``radius`` mm, through the
    components ``carried`` (indices) that turn on it."""

    name: str
    xy: np.ndarray
    carried: list[int]
    radius: float = 1.5


@dataclasses.dataclass
class SupportPlan:
    """Walls (slice indices), the wall each supported shaft reaches, the shafts left over."""

    walls: list[int]
    wall_z: list[float]
    supported: dict  # shaft name -> list of wall slices it reaches
    unsupported: list[str]
    reach: dict  # shaft name -> sorted slice indices it could reach


def voxelize(swept, zlo: np.ndarray, zhi: np.ndarray, h: float = 1.0, margin: int = 1,
             extra_xy: np.ndarray | None = None) -> Grid:
    """Grid of the swept areas (n shapely geometries, world xy mm) with z-extents
    zlo, zhi (n,) mm. ``margin`` free voxels are added on every side (so the slices just
    behind and in front of the mechanism are always free); ``extra_xy`` (k, 2) points
    the box must also contain (the shafts)."""
    shapely = require("shapely", EXTRA)
    geoms = np.asarray(swept, dtype=object)
    b = shapely.bounds(geoms)
    lo = np.nanmin(b[:, :2], 0) if len(b) else np.zeros(2)
    hi = np.nanmax(b[:, 2:], 0) if len(b) else np.zeros(2)
    if extra_xy is not None and len(extra_xy):
        lo, hi = np.minimum(lo, np.min(extra_xy, 0)), np.maximum(hi, np.max(extra_xy, 0))
    z0, z1 = float(np.min(zlo)), float(np.max(zhi))
    origin = np.array([lo[0], lo[1], z0]) - margin * h
    nx, ny = (np.ceil((hi - lo) / h).astype(int) + 2 * margin).tolist()
    nz = int(np.ceil((z1 - z0) / h - 1e-9)) + 2 * margin
    cx = origin[0] + (np.arange(nx) + 0.5) * h
    cy = origin[1] + (np.arange(ny) + 0.5) * h
    X, Y = np.meshgrid(cx, cy, indexing="ij")
    grown = shapely.buffer(geoms, h / np.sqrt(2), quad_segs=4)  # touches the square -> centre within h/sqrt2
    fp = np.stack([shapely.intersects_xy(g, X, Y) for g in grown]) \
        if len(geoms) else np.zeros((0, nx, ny), bool)
    k0 = np.floor((np.asarray(zlo) - origin[2]) / h + 1e-9).astype(int)
    k1 = np.ceil((np.asarray(zhi) - origin[2]) / h - 1e-9).astype(int)
    return Grid(origin, h, (nx, ny, nz), fp, np.stack([k0, k1], 1))


def shaft_columns(grid: Grid, shaft: Shaft) -> np.ndarray:
    """(nx, ny) bool: voxel columns whose square the shaft's disc touches."""
    h = grid.h
    cx = grid.origin[0] + (np.arange(grid.shape[0]) + 0.5) * h
    cy = grid.origin[1] + (np.arange(grid.shape[1]) + 0.5) * h
    dx = np.maximum(np.abs(cx - shaft.xy[0]) - h / 2, 0)
    dy = np.maximum(np.abs(cy - shaft.xy[1]) - h / 2, 0)
    return dx[:, None] ** 2 + dy[None, :] ** 2 <= shaft.radius ** 2


def reachable(grid: Grid, shaft: Shaft) -> np.ndarray:
    """Slice indices (k,) the shaft can reach through free voxels, above or below its
    components; none when another component sweeps across it between them."""
    nz = grid.shape[2]
    cols = shaft_columns(grid, shaft)
    carried = np.zeros(len(grid.zr), bool)
    carried[list(shaft.carried)] = True
    bot = int(grid.zr[carried, 0].min()) if carried.any() else nz // 2
    top = int(grid.zr[carried, 1].max()) if carried.any() else nz // 2
    hit = (grid.footprint & cols[None]).any((1, 2)) & ~carried  # (n,) others over the shaft
    iz = np.arange(nz)
    blocked = np.zeros(nz, bool)
    for k0, k1 in grid.zr[hit]:
        blocked[k0:k1] = True
    if blocked[bot:top].any():
        return np.zeros(0, int)
    up = iz >= top
    first_up = iz[up & blocked].min(initial=nz)
    down = iz < bot
    last_down = iz[down & blocked].max(initial=-1)
    ok = (up & (iz < first_up)) | (down & (iz > last_down))
    return iz[ok]


def plan(grid: Grid, shafts: list[Shaft], walls: list[int] | None = None) -> SupportPlan:
    """Walls and shaft connections. ``walls`` None: greedy choice, each time the slice that
    supports most still-unsupported shafts (ties: the lowest slice), until no slice adds
    one; else exactly the given slices."""
    reach = {s.name: reachable(grid, s) for s in shafts}
    nz = grid.shape[2]
    R = np.zeros((len(shafts), nz), bool)
    for i, s in enumerate(shafts):
        R[i, reach[s.name]] = True
    if walls is None:
        chosen: list[int] = []
        left = np.ones(len(shafts), bool)
        while left.any():
            gain = R[left].sum(0)
            if gain.max(initial=0) == 0:
                break
            k = int(np.argmax(gain))
            chosen.append(k)
            left &= ~R[:, k]
        walls = sorted(chosen)
    else:
        walls = [int(k) for k in walls]
        for k in walls:
            if not 0 <= k < nz:
                raise ValueError(f"wall slice {k} outside the grid (0..{nz - 1})")
    supported, unsupported = {}, []
    for i, s in enumerate(shafts):
        on = [k for k in walls if R[i, k]]
        if on:
            supported[s.name] = on
        else:
            unsupported.append(s.name)
    return SupportPlan(walls, [grid.slice_z(k) for k in walls], supported, unsupported,
                       {k: v.tolist() for k, v in reach.items()})


def swept_areas(col, traj, outlines: list[np.ndarray]):
    """Swept area (shapely geometry, world xy mm) of each layered component of ``col``
    (``layering.Collisions``) over the cycle, grown by its between-samples pad."""
    shapely = require("shapely", EXTRA)
    from mechhw.design.sweep import world_points

    out = []
    for k, ci in enumerate(col.comp):
        v = np.asarray(outlines[ci], float)
        w = world_points(traj.states[None], np.full(len(v), ci), np.concatenate([v, np.zeros((len(v), 1))], 1)[None],
                         planar=traj.model.planar)[0, :, :, :2]
        polys = shapely.polygons(w)
        out.append(shapely.buffer(shapely.union_all(polys), 0.5 * col.pad[k], quad_segs=4))
    return out


def design_supports(col, traj, outlines, z: np.ndarray, thickness: np.ndarray, h: float = 1.0,
                    shaft_radius: float = 1.5, walls: list[int] | None = None) -> tuple[Grid, SupportPlan]:
    """Grid and support plan of a layered design: components of ``col`` at z (n,) mm with
    ``thickness`` (n,) mm; every pin to the ground (``col.shafts``) is a shaft, carrying
    every layered component pinned to the ground at the same point (within 1e-6 mm)."""
    swept = swept_areas(col, traj, outlines)
    zlo, zhi = np.asarray(z) - np.asarray(thickness) / 2, np.asarray(z) + np.asarray(thickness) / 2
    by_xy: dict = {}
    for name, k, xy in col.shafts:
        key = tuple(np.round(np.asarray(xy, float) / 1e-6).astype(np.int64))
        if key in by_xy:
            by_xy[key][1].append(k)
            by_xy[key][0].append(name)
        else:
            by_xy[key] = ([name], [k], np.asarray(xy, float))
    shafts = [Shaft(" + ".join(names), xy, sorted(set(ks)), shaft_radius) for names, ks, xy in by_xy.values()]
    extra = np.array([s.xy for s in shafts]).reshape(-1, 2)
    grid = voxelize(swept, zlo, zhi, h, extra_xy=extra)
    return grid, plan(grid, shafts, walls)
