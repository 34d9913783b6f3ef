"""Broad phase of the exact intersection check: which placed pairs of parts could meet.

Every part is cut into z slabs at the heights of its vertices, and each slab is its 2-D
shadow (``Manifold.project`` of the part trimmed to the slab) with its z range. At a phase
whose placements keep the z axis (a planar mechanism: world z = +-local z + c), two parts
can share volume only if a slab of one and a slab of the other overlap in z and their
shadows, placed by the 2-D part of the transform, intersect: a common point lies in a slab
of each, with its z in both ranges and its (x, y) in both shadows. So ``candidates`` never
drops a pair that shares volume; the pairs it keeps are intersected exactly by the caller.
A part whose placement tilts its z axis is kept whenever its bounding box meets the other's.
Shadows are grown by ``EPS`` mm and z ranges by as much, far above the float error (1e-12 mm)
of placing them apart from manifold3d. Lengths mm.
"""

from __future__ import annotations

import functools

import numpy as np

from mechhw.errors import require

EPS = 1e-6  # mm added around every shadow and z range
MAX_SLABS = 8  # a part with more vertex heights than this is one slab (its whole shadow)


def slabs(solid) -> list[tuple[float, float, object]]:
    """[(z0, z1, shapely geometry of the shadow in the print frame)] covering ``solid``'s z range, mm."""
    shapely = require("shapely", "sat")
    z = np.asarray(solid.to_mesh().vert_properties, float)[:, 2]
    if not len(z):
        return []
    cuts = np.unique(np.round(z, 9))
    if len(cuts) - 1 > MAX_SLABS or len(cuts) < 2:
        cuts = np.array([z.min(), z.max()])
    out = []
    for z0, z1 in zip(cuts[:-1], cuts[1:]):
        piece = solid.trim_by_plane((0.0, 0.0, 1.0), float(z0)).trim_by_plane((0.0, 0.0, -1.0), -float(z1))
        if piece.is_empty() and len(cuts) > 2:
            continue
        rings = [shapely.polygons(np.asarray(p, float)) for p in (piece if not piece.is_empty() else solid).project().to_polygons()
                 if len(p) >= 3]
        if not rings:
            continue
        shadow = functools.reduce(shapely.symmetric_difference, rings)  # even-odd: holes, islands in them
        out.append((float(z0) - EPS, float(z1) + EPS, shapely.buffer(shadow, EPS, quad_segs=1)))
    return out


def candidates(part_slabs: list, place: np.ndarray, triples: np.ndarray) -> np.ndarray:
    """The rows of ``triples`` (n, 3) (phase index t, part i, part j) whose parts could meet, (m, 3).

    ``part_slabs``: ``slabs`` of each part (P,); ``place``: (T, P, 4, 4) placements mm.
    """
    shapely = require("shapely", "sat")
    triples = np.asarray(triples, int).reshape(-1, 3)
    if not len(triples):
        return triples
    R = place[..., :3, :3]
    flat = np.all(np.abs(R[..., 2, :2]) < 1e-9, -1) & np.all(np.abs(R[..., :2, 2]) < 1e-9, -1) \
        & (np.abs(np.abs(R[..., 2, 2]) - 1) < 1e-9)  # (T, P): the z axis kept
    owner = np.concatenate([np.full(len(s), p) for p, s in enumerate(part_slabs)] + [np.zeros(0, int)]).astype(int)
    geoms = np.array([g for s in part_slabs for _, _, g in s] + [None], dtype=object)[:-1]
    zr = np.array([(a, b) for s in part_slabs for a, b, _ in s], float).reshape(-1, 2)
    first = np.concatenate([[0], np.cumsum([len(s) for s in part_slabs])])
    coords, cidx = shapely.get_coordinates(geoms, return_index=True)
    keep = np.zeros(len(triples), bool)
    keep |= ~(flat[triples[:, 0], triples[:, 1]] & flat[triples[:, 0], triples[:, 2]])  # tilted: kept as is
    for t in np.unique(triples[:, 0]):
        rows = np.flatnonzero((triples[:, 0] == t) & ~keep)
        if not len(rows):
            continue
        M = place[t][owner]  # (S, 4, 4)
        # slab pairs of each candidate pair, as (row, slab of i, slab of j)
        i, j = triples[rows, 1], triples[rows, 2]
        ni, nj = first[i + 1] - first[i], first[j + 1] - first[j]
        r = np.repeat(np.arange(len(rows)), ni * nj)
        k = np.arange(len(r)) - np.repeat(np.cumsum(ni * nj) - ni * nj, ni * nj)
        si = first[i][r] + k // nj[r]
        sj = first[j][r] + k % nj[r]
        zw = M[:, 2, 2, None] * zr + M[:, 2, 3, None]
        zw = np.sort(zw, 1)
        zok = (np.minimum(zw[si, 1], zw[sj, 1]) - np.maximum(zw[si, 0], zw[sj, 0])) >= 0
        r, si, sj = r[zok], si[zok], sj[zok]
        if not len(r):
            continue
        used = np.unique(np.concatenate([si, sj]))
        m = np.isin(cidx, used)
        xy = np.einsum("nij,nj->ni", M[cidx[m], :2, :2], coords[m]) + M[cidx[m], :2, 3]
        world = np.empty(len(geoms), dtype=object)
        world[used] = shapely.set_coordinates(shapely.transform(geoms[used], lambda c: c), xy)
        hit = shapely.intersects(world[si], world[sj])
        keep[rows[np.unique(r[hit])]] = True
    return triples[keep]
