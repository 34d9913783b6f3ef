"""Printable solids from plain geometry: links, plates, pins, caps, gears, walls (paper Sec. 6.4).

Every function takes numbers and arrays (mm) and returns a ``manifold3d.Manifold`` in its
print frame: the part stands on z = 0 and rises to its thickness. Circles become regular
polygons within ``PrintProfile.arc_tolerance`` of the true circle, and on the side that
keeps a fit: outer boundaries and pins are inscribed in their circle (never more
material than drawn), holes are circumscribed (never less room than drawn), so a pin in
its hole keeps at least the profile's radial clearance.
"""

from __future__ import annotations

import math

import numpy as np

from mechhw.design.printing import PrintProfile, circle_segments
from mechhw.errors import require


def m3():
    """The manifold3d module (MissingExtra naming the ``fab`` extra if absent)."""
    return require("manifold3d", "fab")


def circle(centre, radius: float, n: int, outside: bool = False) -> np.ndarray:
    """Regular n-gon around ``centre`` (2,), counter-clockwise, (n, 2) mm.

    ``outside=False``: vertices on the circle (inscribed); ``outside=True``: edges tangent
    to it (circumscribed, vertex radius ``r / cos(pi/n)``).
    """
    rv = radius / math.cos(math.pi / n) if outside else radius
    a = 2 * np.pi * np.arange(n) / n
    return np.asarray(centre, float)[None, :2] + rv * np.stack([np.cos(a), np.sin(a)], axis=1)


def segments(radius: float, profile: PrintProfile) -> int:
    """Polygon sides for a circle of ``radius`` mm at the profile's arc tolerance."""
    return circle_segments(radius, profile.arc_tolerance)


def polygon_area(poly) -> float:
    """Signed shoelace area of a closed polygon (k, 2), mm^2 (positive counter-clockwise)."""
    p = np.asarray(poly, float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def section(outline, holes=()) -> "object":
    """A CrossSection: the closed polygon ``outline`` (k, 2) minus the polygons ``holes``."""
    M = m3()
    out = np.asarray(outline, float)
    if out.ndim != 2 or out.shape[1] != 2 or len(out) < 3:
        raise ValueError(f"an outline is a (k >= 3, 2) polygon, got shape {out.shape}")
    if polygon_area(out) < 0:
        out = out[::-1]
    cs = M.CrossSection([np.ascontiguousarray(out)])
    return subtract_holes(cs, holes)


def subtract_holes(cs, holes):
    """``cs`` minus every polygon of ``holes`` (each (k, 2)), as one batched boolean."""
    M = m3()
    hs = [M.CrossSection([np.ascontiguousarray(np.asarray(h, float))]) for h in holes]
    if not hs:
        return cs
    return M.CrossSection.batch_boolean([cs, *hs], M.OpType.Subtract)


def hole_polygons(centres, radius: float, profile: PrintProfile) -> list[np.ndarray]:
    """Circumscribed hole polygons of ``radius`` at each of ``centres`` (h, 2)."""
    n = segments(radius, profile)
    return [circle(c, radius, n, outside=True) for c in np.asarray(centres, float).reshape(-1, 2)]


def link_section(points, hole_centres, profile: PrintProfile, outer_radius: float | None = None):
    """A link's outline: the convex hull of discs of ``outer_radius`` at ``points`` (k, 2), minus pin holes.

    Two points give a stadium; one point a disc. ``outer_radius`` defaults to the
    profile's ``link_radius`` (pin hole radius + link margin).
    """
    M = m3()
    r = profile.link_radius if outer_radius is None else outer_radius
    pts = np.asarray(points, float).reshape(-1, 2)
    if not len(pts):
        raise ValueError("a link needs at least one point")
    n = segments(r, profile)
    discs = np.concatenate([circle(p, r, n) for p in pts])
    outer = M.CrossSection.hull_points(np.ascontiguousarray(discs)) if len(pts) > 1 else M.CrossSection([discs])
    return subtract_holes(outer, hole_polygons(hole_centres, profile.pin_hole_radius, profile))


def extrude(cs, thickness: float):
    """Extrude a CrossSection from z = 0 to ``thickness`` mm."""
    if not thickness > 0:
        raise ValueError(f"thickness must be > 0 mm, got {thickness}")
    return m3().Manifold.extrude(cs, float(thickness))


def link(points, hole_centres, thickness: float, profile: PrintProfile):
    """A link plate: hull of its points with pin holes, ``thickness`` mm."""
    return extrude(link_section(points, hole_centres, profile), thickness)


def gear_section(outline, bore_radius: float | None, profile: PrintProfile, holes=(), bore_centre=(0.0, 0.0)):
    """A gear's outline (any closed polygon (k, 2), teeth included) minus its bore and ``holes`` centres."""
    hs = hole_polygons(np.asarray(holes, float).reshape(-1, 2), profile.pin_hole_radius, profile)
    if bore_radius is not None:
        hs = hole_polygons([bore_centre], bore_radius, profile) + hs
    return section(outline, hs)


def gear(outline, thickness: float, profile: PrintProfile, bore_radius: float | None = None, holes=()):
    """A gear solid from its 2-D tooth outline (k, 2), centred on (0, 0), with a bore (default: pin hole)."""
    bore = profile.pin_hole_radius if bore_radius is None else bore_radius
    return extrude(gear_section(outline, bore, profile, holes), thickness)


def wall(outline, thickness: float, bearings, profile: PrintProfile):
    """A support wall: plate ``outline`` (k, 2) with a bearing hole at each of ``bearings`` (h, 2)."""
    return extrude(section(outline, hole_polygons(bearings, profile.bearing_radius, profile)), thickness)


def disc(radius: float, height: float, profile: PrintProfile, z0: float = 0.0, outside: bool = False):
    """A cylinder of ``radius`` from z0 to z0 + height (inscribed polygon unless ``outside``)."""
    cs = m3().CrossSection([circle((0, 0), radius, segments(radius, profile), outside=outside)])
    return extrude(cs, height).translate((0.0, 0.0, z0))


def pin(shaft_length: float, profile: PrintProfile, radius: float | None = None, head_radius: float | None = None):
    """A pin: a head (``head_height``, ``head_radius``) on z in [0, h], then the shaft up to h + length.

    radius / head_radius default to the profile's pin (``pin_diameter / 2``, ``head_radius``).
    """
    r = profile.pin_diameter / 2 if radius is None else radius
    h = profile.head_height
    head = disc(profile.head_radius if head_radius is None else head_radius, h, profile)
    shaft = disc(r, shaft_length + h, profile)  # overlaps the head: one solid, no coplanar seam
    return head + shaft


def cap(profile: PrintProfile, radius: float | None = None, head_radius: float | None = None):
    """A pin's cap: a disc (``head_height``, ``head_radius``) whose bore fits the shaft with ``cap_fit``.

    With ``cap_fit = 0`` the bore is the shaft's own polygon: the nominal surfaces touch
    (a friction fit once printed, as FDM holes come out slightly undersize; or glue).
    """
    r = profile.pin_diameter / 2 if radius is None else radius
    n = segments(r, profile)  # the shaft's own side count, so the surfaces match
    R = profile.head_radius if head_radius is None else head_radius
    outer = m3().CrossSection([circle((0, 0), R, segments(R, profile))])
    cs = subtract_holes(outer, [circle((0, 0), r + profile.cap_fit, n)])
    return extrude(cs, profile.head_height)


def drill(solid, centres, radius: float, profile: PrintProfile):
    """``solid`` minus vertical through-holes of ``radius`` at ``centres`` (h, 2) (circumscribed)."""
    M = m3()
    pts = np.asarray(centres, float).reshape(-1, 2)
    if not len(pts):
        return solid
    lo, hi = np.asarray(solid.bounding_box()[:3]), np.asarray(solid.bounding_box()[3:])
    cs = M.CrossSection([np.ascontiguousarray(h) for h in hole_polygons(pts, radius, profile)])
    tool = M.Manifold.extrude(cs, float(hi[2] - lo[2]) + 2.0).translate((0.0, 0.0, float(lo[2]) - 1.0))
    return solid - tool


def from_mesh(vertices, faces):
    """A Manifold from a triangle mesh (V, 3) mm, (F, 3) int; ValueError if not a closed 2-manifold."""
    M = m3()
    v = np.ascontiguousarray(np.asarray(vertices, np.float64))
    f = np.ascontiguousarray(np.asarray(faces, np.uint64))
    try:
        solid = M.Manifold(M.Mesh64(vert_properties=v, tri_verts=f))
    except Exception as e:  # manifold3d raises its own error type for open meshes
        raise ValueError(f"not a closed, oriented mesh: {e}") from None
    if solid.is_empty() or solid.volume() <= 0:
        raise ValueError("the mesh encloses no volume")
    return solid


def mesh_arrays(solid) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 mm and faces (F, 3) int64 of a Manifold."""
    mesh = solid.to_mesh64()
    return np.asarray(mesh.vert_properties[:, :3], np.float64), np.asarray(mesh.tri_verts, np.int64)


def section_polygons(cs) -> list[np.ndarray]:
    """Contours (each (k, 2) mm) of a CrossSection: outer ones counter-clockwise, holes clockwise."""
    return [np.asarray(p, float) for p in cs.to_polygons()]


def min_wall(cs) -> float:
    """The smallest distance between two different contours of a CrossSection, mm.

    That is the thinnest wall between a hole and the outside, or between two holes;
    ``inf`` for a section with a single contour.
    """
    polys = section_polygons(cs)
    best = math.inf
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
            best = min(best, _points_to_polygon(polys[i], polys[j]), _points_to_polygon(polys[j], polys[i]))
    return best


def _points_to_polygon(pts: np.ndarray, poly: np.ndarray) -> float:
    """Smallest distance from the vertices ``pts`` (k, 2) to the edges of closed ``poly`` (m, 2)."""
    a = poly
    ab = np.roll(poly, -1, axis=0) - a  # (m, 2)
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    best = np.inf
    step = max(1, 2_000_000 // max(len(a), 1))  # bound the (k, m, 2) temporaries
    for s in range(0, len(pts), step):
        ap = pts[s:s + step, None, :] - a[None, :, :]  # (k, m, 2)
        t = np.clip(np.einsum("kmj,mj->km", ap, ab) / L2, 0.0, 1.0)
        d = ap - t[..., None] * ab[None]
        best = min(best, float(np.min(np.einsum("kmj,kmj->km", d, d))))
    return math.sqrt(best)
