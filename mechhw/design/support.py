"""Support structure (paper Sec. 6.3): wall slots of a layer stack and which shafts they hold.

A layer stack (``stack_grid``) is cut into square voxels of side ``h`` mm in x and y and, in
z, into zones, four per layer: the wall slot below layer k (zone 4k), the heads under it
(4k+1), the layer (4k+2), the caps over it (4k+3), and the slot above the top (4m). A
component (a layered part, or a moving pin between two layers) occupies the voxels its swept
area over the cycle touches, in its zones; whether it is over a shaft (a pin to the ground,
along z) is decided on its geometry, by exact distance. A wall may go in any slot: below the
stack, above it, or between two layers. A shaft reaches the zones above and below its own
parts up to the first component over it (``reachable``), and the zones between its parts when
nothing crosses it there; a slot holds it when the shaft reaches it and the free region around
the shaft in that slot is joined to the rim (``rim_free``, ``slot_reach``: a region a pin's path
encloses is not). The walls are the smallest set of slots that holds every shaft any slot can
hold (``smallest_cover``, ``plan_slots``) or the slots the caller gives; the pins crossing a wall
pass through holes along their paths.

Occupancy is kept per component as a 2-D footprint (n, nx, ny) and a zone range (n, 2), which
makes a slot's free area a small numpy reduction. shapely is imported on first use (extra ``sat``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.errors import require

EXTRA = "sat"  # the extra that holds shapely (beside python-sat)


@dataclasses.dataclass
class Grid:
    """Zone grid of a layer stack (``stack_grid``). ``origin`` (3,) mm of voxel (0, 0, 0)'s low
    corner (z 0: zones are indices, not mm); ``h`` mm; ``shape`` (nx, ny, 4m + 1); ``footprint``
    (n, nx, ny) bool; ``zr`` (n, 2) int half-open zone range; ``geoms`` (n,) shapely geometries of
    the occupants (a shaft meets an occupant by exact distance)."""

    origin: np.ndarray
    h: float
    shape: tuple[int, int, int]
    footprint: np.ndarray
    zr: np.ndarray
    geoms: object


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
    """Walls (slot indices), the walls each supported shaft reaches, the shafts left over."""

    walls: list[int]
    wall_z: list[float]  # bottom z (mm) of each wall, filled by the caller that stacks the layers
    supported: dict  # shaft name -> list of the walls' slots that hold it
    unsupported: list[str]
    reach: dict  # shaft name -> sorted slots that could hold it
    why: dict = dataclasses.field(default_factory=dict)  # unsupported shaft name -> reason
    exact: bool = True  # the walls are a proven smallest cover (plan_slots), or were given


def footprints(swept, h: float = 1.0, margin: int = 1, extra_xy: np.ndarray | None = None):
    """The xy raster of a grid: (origin (2,) mm, (nx, ny), footprint (n, nx, ny) bool) of the
    geometries' bounding box (and the points ``extra_xy`` (k, 2)) with ``margin`` free voxels on
    every side, a voxel marked where its square touches the geometry (its centre within h/sqrt2)."""
    shapely = require("shapely", EXTRA)
    geoms = np.asarray(swept, dtype=object)
    b = shapely.bounds(geoms)
    lo = np.nanmin(b[:, :2], 0) if len(b) else np.zeros(2)
    hi = np.nanmax(b[:, 2:], 0) if len(b) else np.zeros(2)
    if extra_xy is not None and len(extra_xy):
        lo, hi = np.minimum(lo, np.min(extra_xy, 0)), np.maximum(hi, np.max(extra_xy, 0))
    origin = np.asarray(lo, float) - margin * h
    nx, ny = (np.ceil((hi - lo) / h).astype(int) + 2 * margin).tolist()
    cx = origin[0] + (np.arange(nx) + 0.5) * h
    cy = origin[1] + (np.arange(ny) + 0.5) * h
    grown = shapely.buffer(geoms, h / np.sqrt(2), quad_segs=4)  # touches the square -> centre within h/sqrt2
    shapely.prepare(grown)
    fp = np.zeros((len(geoms), nx, ny), bool)
    gb = shapely.bounds(grown)
    i0 = np.clip(np.floor((gb[:, 0] - origin[0]) / h).astype(int), 0, nx)  # each geometry tests its own box
    i1 = np.clip(np.ceil((gb[:, 2] - origin[0]) / h).astype(int) + 1, 0, nx)
    j0 = np.clip(np.floor((gb[:, 1] - origin[1]) / h).astype(int), 0, ny)
    j1 = np.clip(np.ceil((gb[:, 3] - origin[1]) / h).astype(int) + 1, 0, ny)
    for k, g in enumerate(grown):
        X, Y = np.meshgrid(cx[i0[k]:i1[k]], cy[j0[k]:j1[k]], indexing="ij")
        fp[k, i0[k]:i1[k], j0[k]:j1[k]] = shapely.intersects_xy(g, X, Y)
    return origin, (nx, ny), fp


def _column(grid: Grid, shaft: Shaft):
    """(cover (n, nz) bool: occupant i is over the shaft in zone z, bottom and top (half-open)
    of the shaft's own components' zone range)."""
    shapely = require("shapely", EXTRA)
    nz = grid.shape[2]
    carried = np.zeros(len(grid.zr), bool)
    carried[list(shaft.carried)] = True
    bot = int(grid.zr[carried, 0].min()) if carried.any() else nz // 2
    top = int(grid.zr[carried, 1].max()) if carried.any() else nz // 2
    hit = shapely.distance(grid.geoms, shapely.points(shaft.xy)) < shaft.radius
    hit &= ~carried  # (n,) others over the shaft
    iz = np.arange(nz)
    cover = hit[:, None] & (iz[None] >= grid.zr[:, :1]) & (iz[None] < grid.zr[:, 1:])
    return cover, bot, top


def reachable(grid: Grid, shaft: Shaft) -> np.ndarray:
    """Zones (k,) the shaft can reach above and below its components, up to the first other
    occupant over it (by exact distance); none when another occupant sweeps across it between
    its components."""
    nz = grid.shape[2]
    cover, bot, top = _column(grid, shaft)
    iz = np.arange(nz)
    blocked = cover.any(0)
    if blocked[bot:top].any():
        return np.zeros(0, int)
    up = iz >= top
    first_up = iz[up & blocked].min(initial=nz)
    down = iz < bot
    last_down = iz[down & blocked].max(initial=-1)
    ok = (up & (iz < first_up)) | (down & (iz > last_down))
    return iz[ok]


def _held(shafts: list[Shaft], walls: list[int], R: np.ndarray) -> tuple[dict, list[str]]:
    """Shaft name -> the walls of ``walls`` it reaches (``R`` (shafts, slots) bool), and the
    names of the shafts that reach none."""
    supported, unsupported = {}, []
    for i, s in enumerate(shafts):
        on = [k for k in walls if R[i, k]]
        if on:
            supported[s.name] = on
        else:
            unsupported.append(s.name)
    return supported, unsupported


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


# ----- walls in a layer stack (z index = zone: see the module doc) ------------------------------
def stack_grid(parts, part_layer, pins=(), pin_span=(), m: int | None = None, h: float = 1.0,
               extra_xy: np.ndarray | None = None, margin: int = 2) -> Grid:
    """Zone grid of a layer stack. ``parts`` swept areas (n shapely geometries, world xy mm)
    on layers ``part_layer`` (n,) int; ``pins`` the swept areas (p,) of the moving pins (the
    disc of their heads over the cycle) joining layers ``pin_span`` (p, 2) int. A pin occupies
    its heads' zone under its lower layer through its caps' zone over its upper one, so the
    slots it crosses. ``m`` layers (default: the highest part layer + 1): 4m + 1 zones.
    Occupants 0..n-1 are the parts, n..n+p-1 the pins. ``margin`` free voxels on every side.
    Whether an occupant is over a shaft is decided on the geometries (exact distance); the
    voxels decide which free regions reach the rim."""
    geoms = list(parts) + list(pins)
    origin, (nx, ny), fp = footprints(geoms, h, margin, extra_xy)
    L = np.asarray(part_layer, int).reshape(-1)
    m = int(L.max(initial=0)) + 1 if m is None else int(m)
    span = np.sort(np.asarray(pin_span, int).reshape(-1, 2), 1)
    if len(L) and (L.min() < 0 or L.max() >= m) or len(span) and (span.min() < 0 or span.max() >= m):
        raise ValueError(f"layers must lie in 0..{m - 1}")
    zr = np.concatenate([np.stack([4 * L + 2, 4 * L + 3], 1), np.stack([4 * span[:, 0] + 1, 4 * span[:, 1] + 4], 1)])
    return Grid(np.array([origin[0], origin[1], 0.0]), h, (nx, ny, 4 * m + 1), fp, zr.reshape(-1, 2).astype(int),
                np.asarray(geoms, dtype=object))


def rim_free(grid: Grid) -> np.ndarray:
    """(m + 1, nx, ny) bool: per wall slot of a zone grid, the free voxels joined (4-connected)
    to the grid's rim: where a wall can stand and still reach out of the mechanism (a region a
    pin's path encloses is not)."""
    from scipy import ndimage

    nx, ny, nz = grid.shape
    out = np.zeros(((nz - 1) // 4 + 1, nx, ny), bool)
    for s in range(len(out)):
        over = (grid.zr[:, 0] <= 4 * s) & (grid.zr[:, 1] > 4 * s)
        free = ~grid.footprint[over].any(0)
        lab, _ = ndimage.label(free)
        rim = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        out[s] = np.isin(lab, rim[rim > 0])
    return out


def slot_reach(grid: Grid, shaft: Shaft, rim: np.ndarray | None = None) -> np.ndarray:
    """Wall slots (k,) of a zone grid that can hold the shaft: slots it reaches through free
    voxels above or below its parts, and (when nothing crosses it between its parts) the slots
    between them; in each, the voxel at its axis must be free and joined to the rim (``rim_free``)."""
    rim = rim_free(grid) if rim is None else rim
    cover, bot, top = _column(grid, shaft)
    blocked = cover.any(0)
    if blocked[bot:top].any():
        return np.zeros(0, int)
    iz = np.arange(grid.shape[2])
    zones = np.union1d(reachable(grid, shaft), iz[bot:top])
    slots = zones[zones % 4 == 0] // 4
    i, j = _axis_voxel(grid, shaft)
    return np.array([k for k in slots if rim[k][i, j]], int)


def _axis_voxel(grid: Grid, shaft: Shaft) -> tuple[int, int]:
    """Indices of the voxel column holding the shaft's axis."""
    i, j = np.floor((np.asarray(shaft.xy, float) - grid.origin[:2]) / grid.h).astype(int)
    return int(np.clip(i, 0, grid.shape[0] - 1)), int(np.clip(j, 0, grid.shape[1] - 1))


def smallest_cover(R: np.ndarray, cost: np.ndarray | None = None, limit: int = 200_000) -> tuple[list[int], bool]:
    """Fewest columns of R (S, K) bool whose rows' union holds every coverable row (rows
    with no True are left out). Ties: the lowest total ``cost`` (K,), then the most True
    entries covered (shafts held at two walls), then the lowest columns. Exact by enumeration
    of column subsets by size; past ``limit`` subsets, the greedy cover. Returns (sorted
    columns, exact)."""
    import itertools
    import math

    R = np.asarray(R, bool)
    cost = np.zeros(R.shape[1]) if cost is None else np.asarray(cost, float)
    need = R.any(1)
    if not need.any():
        return [], True
    cand = [k for k in range(R.shape[1]) if R[need, k].any()]
    n_sub = 0
    for size in range(1, len(cand) + 1):
        n_sub += math.comb(len(cand), size)
        if n_sub > limit:
            break
        combos = np.array(list(itertools.combinations(cand, size)), int)  # (C, size)
        held = R[need][:, combos]  # (S', C, size)
        ok = held.any(2).all(0)
        if ok.any():
            c = combos[ok]
            order = np.lexsort(tuple(c[:, ::-1].T) + (-R[:, c].sum((0, 2)), cost[c].sum(1)))
            return sorted(c[order[0]].tolist()), True
    chosen, left = [], need.copy()
    while left.any():
        gain = R[left].sum(0) - 1e-6 * cost
        k = int(np.argmax(gain))
        chosen.append(k)
        left &= ~R[:, k]
    return sorted(chosen), False


def plan_slots(grid: Grid, shafts: list[Shaft], walls: list[int] | None = None, cost: np.ndarray | None = None,
               names: list[str] | None = None) -> SupportPlan:
    """Walls in the slots of a zone grid (``stack_grid``) and the shafts they hold.

    ``walls`` None: the smallest set of slots that holds every shaft any slot can hold
    (``smallest_cover`` with ``cost`` (m + 1,) per slot); else exactly the given slots.
    ``names`` (occupants,) name the parts and pins that block an unsupported shaft in ``why``.
    ``wall_z`` is left empty: the heights come with the stack the walls are inserted in."""
    m1 = (grid.shape[2] - 1) // 4 + 1
    rim = rim_free(grid)
    reach = {s.name: slot_reach(grid, s, rim) for s in shafts}
    R = np.zeros((len(shafts), m1), bool)
    for i, s in enumerate(shafts):
        R[i, reach[s.name]] = True
    exact = True
    if walls is None:
        walls, exact = smallest_cover(R, cost)
    else:
        walls = sorted({int(k) for k in walls})
        for k in walls:
            if not 0 <= k < m1:
                raise ValueError(f"wall slot {k} outside the stack (0..{m1 - 1})")
    supported, unsupported = _held(shafts, walls, R)
    why = {s.name: _why(grid, s, reach[s.name], walls, rim, names) for s in shafts if s.name in unsupported}
    return SupportPlan(walls, [], supported, unsupported, {k: v.tolist() for k, v in reach.items()}, why, exact)


def _why(grid: Grid, shaft: Shaft, reach, walls, rim, names) -> str:
    """Why no chosen slot holds the shaft, naming what is in the way."""
    names = names or [f"#{i}" for i in range(len(grid.zr))]
    cover, bot, top = _column(grid, shaft)

    def who(z0, z1):
        hit = np.flatnonzero(cover[:, z0:z1].any(1))
        return ", ".join(f"'{names[i]}'" for i in hit[:3]) + (" ..." if len(hit) > 3 else "")

    if cover[:, bot:top].any():
        return f"{who(bot, top)} sweep(s) across it between its own parts"
    if len(reach):
        return f"it can be held only in slot(s) {list(map(int, reach))}, where no wall was chosen"
    blocked = cover.any(0)
    z = np.flatnonzero(blocked)
    below, above = z[z < bot], z[z >= top]
    parts = []
    if len(below):
        parts.append(f"below, {who(below.max(), below.max() + 1)}")
    if len(above):
        parts.append(f"above, {who(above.min(), above.min() + 1)}")
    i, j = _axis_voxel(grid, shaft)
    between = range(below.max(initial=-1) + 1, above.min(initial=grid.shape[2]))  # zones the shaft reaches
    enclosed = [k for k in range(len(rim)) if 4 * k in between and not rim[k][i, j]]
    if enclosed:
        parts.append(f"in slot(s) {enclosed} a pin's path encloses it")
    return "; ".join(parts) + ": no slot can hold it"
