"""2-D outlines of components in their own frame, for collision sets and supports.

A link is the convex hull of its points buffered by half its print width (round ends);
a gear is its tip circle; a character part is its own polygon. Every outline is a convex
or simple polygon given as vertices (h, 2) mm in the component's local xy plane,
counter-clockwise, first vertex not repeated. Round parts are polygons with
``segments`` vertices on the circle (inscribed: the true circle bulges out by at most
``r (1 - cos(pi / segments))``).
"""

from __future__ import annotations

import numpy as np

SEGMENTS = 32  # vertices per full circle


def convex_hull(xy: np.ndarray) -> np.ndarray:
    """Convex hull (h, 2) of points (k, 2), counter-clockwise (monotone chain); fewer than
    three distinct points come back as they are (unique, sorted)."""
    p = np.unique(np.round(np.asarray(xy, float).reshape(-1, 2), 12), axis=0)
    if len(p) < 3:
        return p

    def chain(pts):
        out: list[np.ndarray] = []
        for q in pts:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lo, hi = chain(p), chain(p[::-1])
    return np.array(lo[:-1] + hi[:-1])


def circle(centre, radius: float, segments: int = SEGMENTS) -> np.ndarray:
    """Regular polygon (segments, 2) inscribed in a circle, mm."""
    a = 2 * np.pi * np.arange(segments) / segments
    c = np.asarray(centre, float)[:2]
    return c + radius * np.stack([np.cos(a), np.sin(a)], 1)


def link_outline(points_xy: np.ndarray, width: float, segments: int = SEGMENTS) -> np.ndarray:
    """A link: the hull of its points (k, 2) buffered by ``width / 2`` (mm), as (h, 2).

    Computed as the hull of a circle of radius width/2 around every point, which is the
    exact Minkowski sum of the hull and the (polygonal) disc.
    """
    pts = np.asarray(points_xy, float).reshape(-1, 2)
    if not len(pts):
        raise ValueError("a link outline needs at least one point")
    disc = circle((0.0, 0.0), width / 2, segments)
    return convex_hull((pts[:, None, :] + disc[None]).reshape(-1, 2))


def gear_outline(centre, tip_radius: float, segments: int = 2 * SEGMENTS) -> np.ndarray:
    """A gear: its tip circle (segments, 2) mm about ``centre`` (local xy)."""
    return circle(centre, tip_radius, segments)


def polygon_outline(vertices) -> np.ndarray:
    """A character part: its polygon (h, 2) mm, made counter-clockwise, closing vertex dropped."""
    v = np.asarray(vertices, float).reshape(-1, 2)
    if len(v) > 1 and np.allclose(v[0], v[-1]):
        v = v[:-1]
    if len(v) < 3:
        raise ValueError("a polygon outline needs at least three vertices")
    area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    return v if area2 > 0 else v[::-1]


def component_outlines(model, width: float, gears: dict | None = None, polygons: dict | None = None,
                       segments: int = SEGMENTS) -> list[np.ndarray]:
    """Outline (h_i, 2) of every component of a compiled model, in ``model.comp_names`` order.

    ``gears`` {name: (centre (2,), tip radius)} and ``polygons`` {name: vertices (h, 2)}
    override the default (a link of print ``width`` mm around the component's points);
    ``segments`` vertices per full circle.
    A component with no points and no override gets a disc of ``width`` about its origin.
    """
    gears, polygons = gears or {}, polygons or {}
    local = model.params.points[0]
    out = []
    for i, name in enumerate(model.comp_names):
        if name in polygons:
            out.append(polygon_outline(polygons[name]))
        elif name in gears:
            centre, r = gears[name]
            out.append(gear_outline(centre, r, 2 * segments))
        else:
            pts = local[model.point_comp == i, :2]
            out.append(link_outline(pts if len(pts) else np.zeros((1, 2)), width, segments))
    return out
