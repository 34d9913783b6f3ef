"""Geometry and builders of the built-in mechanism types (conventions: ``mechanisms``).

For every type: its parameter names and documentation, a vectorized closed-form geometry
``P (B, k), t (n,) -> points (B, n, 2)`` mm, the validity check on it and the builder of
the drawn Assembly. ``mechanisms`` registers them as ``MechanismType`` s.
"""

from __future__ import annotations

import numpy as np

from mechhw.design.assembly import (
    Assembly,
    Component,
    Driver,
    Fixed,
    Marker,
    Phase,
    Pin,
    PointOnLine,
    PointRef,
)

LINK_MASS_PER_MM = 1e-4  # kg/mm: 1 g per 10 mm of bar
GEAR_THICKNESS = 3.0  # mm
PLA_DENSITY = 1.24e-6  # kg/mm^3
GRAVITY = (0.0, -9.81, 0.0)  # m/s^2
MIN_TRANSMISSION = np.deg2rad(10.0)  # rad, every loop of the database types
JANSEN_MIN_TRANSMISSION = np.deg2rad(5.0)  # rad; the holy numbers reach 8.7 deg at J2
MIN_SLOT_DISTANCE = 5.0  # mm, geared slider: swivel never closer to the link's pin
SLOT_END = 5.0  # mm, geared slider: link material beyond the farthest swivel position
CHECK_STEPS = 720  # phases per cycle for the sampled (non closed-form) checks
GEAR_RATIOS = (-2.0, -1.0, 1.0, 2.0)


# ----- geometry kernels (vectorized: leading axes broadcast) -------------------------------
def _perp(e: np.ndarray) -> np.ndarray:
    """Rotate 2-vectors (..., 2) by +90 degrees."""
    return np.stack([-e[..., 1], e[..., 0]], axis=-1)


def _polar(r, ang) -> np.ndarray:
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=-1)


def _intersect(p1, r1, p2, r2, sign: float):
    """Circle (p1, r1) with circle (p2, r2), the point left (sign +1) or right (-1) of p1->p2.

    ``p1, p2 (..., 2)``; returns ``(x (..., 2), c (...))`` where ``c = cos`` of the angle at x
    between the two radii (the transmission angle); ``|c| > 1`` means the loop cannot close
    (x is then NaN).
    """
    dv = p2 - p1
    dist = np.linalg.norm(dv, axis=-1)
    c = (r1**2 + r2**2 - dist**2) / (2.0 * r1 * r2)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = dv / dist[..., None]
        a = (r1**2 - r2**2 + dist**2) / (2.0 * dist)
        h = np.sqrt(r1**2 - a**2)
    x = p1 + a[..., None] * e + sign * h[..., None] * _perp(e)
    return x, c


def _lift(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([xy, np.zeros(xy.shape[:-1] + (1,))], axis=-1)


def _attach(base, tip, u, v):
    """Point at (u, v) in the frame with origin ``base`` and x axis towards ``tip``."""
    e = tip - base
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    return base + u[..., None] * e + v[..., None] * _perp(e)


def _margin_reasons(loops, t, limit_rad) -> list[str | None]:
    """``loops``: [(label, c (B, n))]; the first loop that fails per row, worded for users."""
    B = loops[0][1].shape[0]
    out: list[str | None] = [None] * B
    for label, c in loops:
        c = np.broadcast_to(c, (B, len(t)))
        ac = np.abs(c)
        worst = np.argmax(np.where(np.isnan(ac), np.inf, ac), axis=1)
        w_all = ac[np.arange(B), worst]
        with np.errstate(invalid="ignore"):
            failing = ~(w_all <= np.cos(limit_rad))  # NaN (no closure) fails too
        for i in np.flatnonzero(failing):
            if out[i] is not None:
                continue
            w = w_all[i]
            if not w <= 1.0:
                out[i] = f"{label} cannot close at phase {t[worst[i]]:.3f} rev (unreachable)"
            elif np.arccos(w) < limit_rad:
                out[i] = (f"{label}: transmission angle {np.degrees(np.arccos(w)):.1f} deg at phase "
                          f"{t[worst[i]]:.3f} rev is below {np.degrees(limit_rad):.0f} deg (near a dead point)")
    return out


def _check_phases() -> np.ndarray:
    return np.arange(CHECK_STEPS) / CHECK_STEPS


# ----- assembly helpers ----------------------------------------------------------------------
def _pts(**xy) -> dict[str, np.ndarray]:
    return {k: np.array([float(v[0]), float(v[1]), 0.0]) for k, v in xy.items()}


def _link(name: str, points: dict[str, np.ndarray], bars: list[tuple[str, str]] | None = None) -> Component:
    """A link of bars at LINK_MASS_PER_MM; default bars: one for two points, a triangle for three."""
    keys = list(points)
    if bars is None:
        bars = [(keys[0], keys[1])] if len(keys) == 2 else [(keys[i], keys[(i + 1) % len(keys)]) for i in range(len(keys))]
    lengths = np.array([np.linalg.norm(points[a] - points[b]) for a, b in bars])
    mids = np.array([(points[a] + points[b]) / 2.0 for a, b in bars])
    total = float(lengths.sum())
    com = (lengths[:, None] * mids).sum(axis=0) / total if total > 0 else mids.mean(axis=0)
    # about z through the com: exact for any in-plane bar (z is a principal axis of a planar
    # body); the in-plane moments depend on the bar directions and are left at 0
    m_i = LINK_MASS_PER_MM * lengths
    izz = float(np.sum(m_i * lengths**2 / 12.0 + m_i * np.sum((mids - com) ** 2, axis=1)))
    return Component(name, points=points, mass=LINK_MASS_PER_MM * total, com=com, inertia=np.array([0.0, 0.0, izz]))


def _gear(name: str, centre, radius: float, pin_name: str, pin) -> Component:
    """A gear on a shaft: its frame sits at the shaft centre, since a Fixed connection with a
    free phase turns a component about its own origin (paper Sec. 3.1)."""
    c = np.array([centre[0], centre[1], 0.0])
    pts = {"O": np.zeros(3), pin_name: np.array([pin[0], pin[1], 0.0]) - c, "pitch": np.array([radius, 0.0, 0.0])}
    mass = float(PLA_DENSITY * GEAR_THICKNESS * np.pi * radius**2)
    inertia = mass * radius**2 * np.array([0.25, 0.25, 0.5])  # thin disc, principal along local axes
    return Component(name, points=pts, position=c, mass=mass, com=np.zeros(3), inertia=inertia)


def _pin(a: str, b: str) -> Pin:
    ca, pa = a.split(".")
    cb, pb = b.split(".")
    return Pin(PointRef(ca, pa), PointRef(cb, pb))


def gear_radii(assembly: Assembly) -> dict[str, float]:
    """Pitch radius (mm) of every component that has points ``O`` and ``pitch``."""
    return {c.name: float(np.linalg.norm(c.points["pitch"] - c.points["O"]))
            for c in assembly.components if "pitch" in c.points and "O" in c.points}


def pitch_radii(ratio: float, distance: float) -> tuple[float, float]:
    """Pitch radii (r1, r2) of a gear pair with ``omega2/omega1 = ratio`` at shaft ``distance``."""
    k = abs(ratio)
    span = distance if ratio < 0 else 2.0 * distance / 3.0  # positive: room for an idler
    return span * k / (1.0 + k), span / (1.0 + k)


def _cols(P, names):
    return [P[:, i, None] for i in range(len(names))]  # each (B, 1), broadcasting over phases


# ===== four-bar (crank-rocker / drag-link) ===================================================
FOURBAR_NAMES = ("crank", "coupler", "rocker", "ground", "ground_angle", "u", "v")
FOURBAR_DOC = {
    "crank": "crank length A-B (mm)",
    "coupler": "coupler length B-C (mm)",
    "rocker": "rocker length C-D (mm)",
    "ground": "distance between the ground pivots A (origin) and D (mm)",
    "ground_angle": "direction of D seen from A (rad)",
    "u": "coupler point along B->C (mm)",
    "v": "coupler point left of B->C (mm)",
}
FOURBAR_ART = r"""
              P
             / \
            /   C          A  crank axis (origin, driven), D rocker pivot
           B----'\         A-B crank, B-C coupler (carries P), C-D rocker
          /        \       branch: C left of the directed line B->D
         A          D
        ===        ===
"""


def _fourbar_trace(P, t):
    a, b, c, d, phi, u, v = _cols(P, FOURBAR_NAMES)
    th = 2 * np.pi * t[None, :]
    B = _polar(a, th)
    D = _polar(d, phi)
    C, _ = _intersect(B, b, np.broadcast_to(D, B.shape), c, +1.0)
    return _lift(_attach(B, C, u, v))


def _fourbar_check(P):
    a, b, c, d = (P[:, i] for i in range(4))
    out: list[str | None] = []
    # |B - D| sweeps exactly [|d - a|, d + a] over a crank turn: the whole check is closed form.
    far, near = d + a, np.abs(d - a)
    c_far = (b**2 + c**2 - far**2) / (2 * b * c)
    c_near = (b**2 + c**2 - near**2) / (2 * b * c)
    lengths = np.stack([a, b, c, d], axis=1)
    for i in range(len(P)):
        s, l = lengths[i].min(), lengths[i].max()
        pq = lengths[i].sum() - s - l
        if far[i] > b[i] + c[i] or near[i] < abs(b[i] - c[i]):
            grashof = "Grashof but the crank is not the shortest link" if s + l <= pq else \
                f"non-Grashof: s + l = {s + l:.3g} > p + q = {pq:.3g}"
            side = "far" if far[i] > b[i] + c[i] else "near"
            out.append(f"crank cannot turn fully ({grashof}); the loop breaks at the {side} dead centre")
            continue
        worst = min(np.arccos(min(abs(c_far[i]), 1.0)), np.arccos(min(abs(c_near[i]), 1.0)))
        if worst < MIN_TRANSMISSION:
            out.append(f"transmission angle at C reaches {np.degrees(worst):.1f} deg, below "
                       f"{np.degrees(MIN_TRANSMISSION):.0f} deg (near a dead point)")
            continue
        out.append(None)
    return out


def _fourbar_build(p):
    a, b, c, d, phi, u, v = p
    A, B, D = np.zeros(2), np.array([a, 0.0]), d * np.array([np.cos(phi), np.sin(phi)])
    C, _ = _intersect(B, b, D, c, +1.0)
    Pm = _attach(B, C, np.float64(u), np.float64(v))
    comps = [
        Component("ground", points=_pts(A=A, D=D), fixed=True),
        _link("crank", _pts(A=A, B=B)),
        _link("coupler", _pts(B=B, C=C, P=Pm)),
        _link("rocker", _pts(C=C, D=D)),
    ]
    conns = [_pin("ground.A", "crank.A"), _pin("crank.B", "coupler.B"), _pin("coupler.C", "rocker.C"),
             _pin("rocker.D", "ground.D"), Driver("crank", 1.0, 0.0)]
    return Assembly("fourbar", comps, conns, [Marker("P", PointRef("coupler", "P"))], gravity=GRAVITY)


# ===== offset crank-slider ===================================================================
SLIDER_NAMES = ("crank", "rod", "offset", "line_angle", "u", "v")
SLIDER_DOC = {
    "crank": "crank length O-B (mm)",
    "rod": "rod length B-S (mm); S slides on the line",
    "offset": "signed distance of the slider line from the crank axis, along its left normal (mm)",
    "line_angle": "direction of the slider line (rad); S moves along it",
    "u": "rod point along B->S (mm)",
    "v": "rod point left of B->S (mm)",
}
SLIDER_ART = r"""
              P
             /
        B---/-------S          O crank axis (origin, driven), O-B crank, B-S rod (carries P)
       /           [=]         S on the line through L along line_angle (point_on_line)
      O      ------L------     branch: S ahead of B along the line direction
     ===
"""


def _slider_geom(P, t):
    r, l, e, psi, u, v = _cols(P, SLIDER_NAMES)
    th = 2 * np.pi * t[None, :]
    B = _polar(r, th)
    dirn = _polar(np.ones_like(psi), psi)
    nrm = _perp(dirn)
    h = e - (B * nrm).sum(axis=-1)  # signed distance from B to the line along nrm
    with np.errstate(invalid="ignore"):
        S = B + h[..., None] * nrm + np.sqrt(l**2 - h**2)[..., None] * dirn
    return B, S, h / l, u, v, th


def _slider_trace(P, t):
    B, S, _, u, v, th = _slider_geom(P, t)
    return _lift(_attach(B, S, u, v))


def _slider_check(P):
    r, l, e = P[:, 0], P[:, 1], P[:, 2]
    worst = (np.abs(e) + r) / l  # max |h| / l over a turn, closed form
    out: list[str | None] = []
    for i in range(len(P)):
        if worst[i] >= 1.0:
            out.append(f"rod too short: needs rod > crank + |offset| = {r[i] + abs(e[i]):.3g} mm (unreachable)")
        elif np.arccos(worst[i]) < MIN_TRANSMISSION:
            out.append(f"transmission angle at S reaches {np.degrees(np.arccos(worst[i])):.1f} deg, "
                       f"below {np.degrees(MIN_TRANSMISSION):.0f} deg (near a dead point)")
        else:
            out.append(None)
    return out


def _slider_build(p):
    r, l, e, psi, u, v = p
    B, S, _, _, _, _ = _slider_geom(p[None], np.zeros(1))
    B, S = B[0, 0], S[0, 0]
    dirn = np.array([np.cos(psi), np.sin(psi)])
    L = e * _perp(dirn)
    Pm = _attach(B, S, np.float64(u), np.float64(v))
    comps = [
        Component("ground", points=_pts(O=(0, 0), L=L), fixed=True),
        _link("crank", _pts(O=(0, 0), B=B)),
        _link("rod", _pts(B=B, S=S, P=Pm)),
    ]
    conns = [_pin("ground.O", "crank.O"), _pin("crank.B", "rod.B"), Driver("crank", 1.0, 0.0),
             PointOnLine(PointRef("rod", "S"), PointRef("ground", "L"), direction=[dirn[0], dirn[1], 0.0])]
    return Assembly("crank_slider", comps, conns, [Marker("P", PointRef("rod", "P"))], gravity=GRAVITY)


# ===== geared five-bar =======================================================================
FIVEBAR_NAMES = ("distance", "ground_angle", "crank1", "crank2", "phase2", "link1", "link2", "u", "v")
FIVEBAR_DOC = {
    "distance": "distance between the gear shafts O1 (origin) and O2 (mm)",
    "ground_angle": "direction of O2 seen from O1 (rad)",
    "crank1": "crank pin radius B1 on gear 1 (mm)",
    "crank2": "crank pin radius B2 on gear 2 (mm)",
    "phase2": "world angle of gear 2's crank pin in the drawn pose (rad); gear 1's is 0",
    "link1": "link 1 length B1-J (mm); carries P",
    "link2": "link 2 length B2-J (mm)",
    "u": "attachment point along B1->J (mm)",
    "v": "attachment point left of B1->J (mm)",
}
FIVEBAR_ART = r"""
                 P
                /
               J             gear 1 (shaft O1 = origin, driven), gear 2 (shaft O2) with
         link1/ \link2       alpha2 = ratio * alpha1 (Phase); crank pins B1, B2;
             /   \           links B1-J (carries P) and B2-J pinned at J
           B1     B2         branch: J left of the directed line B1->B2
         ( O1 )( O2 )
"""


def _fivebar_geom(P, t, ratio):
    d, phi, r1, r2, th2, L1, L2, u, v = _cols(P, FIVEBAR_NAMES)
    th = 2 * np.pi * t[None, :]
    B1 = _polar(r1, th)
    B2 = _polar(d, phi) + _polar(r2, th2 + ratio * th)
    J, c = _intersect(B1, L1, B2, L2, +1.0)
    return B1, B2, J, c, u, v, th


def _fivebar_trace(ratio):
    def trace(P, t):
        B1, _, J, _, u, v, th = _fivebar_geom(P, t, ratio)
        return _lift(_attach(B1, J, u, v))
    return trace


def _fivebar_check(ratio):
    def check(P):
        t = _check_phases()
        _, _, _, c, _, _, _ = _fivebar_geom(P, t, ratio)
        return _margin_reasons([("link1-link2 loop at J", c)], t, MIN_TRANSMISSION)
    return check


def _fivebar_build(ratio, name):
    def build(p):
        d, phi, r1, r2, th2, L1, L2, u, v = p
        B1, B2, J = (x[0, 0] for x in _fivebar_geom(p[None], np.zeros(1), ratio)[:3])
        O2 = d * np.array([np.cos(phi), np.sin(phi)])
        g1, g2 = pitch_radii(ratio, d)
        Pm = _attach(B1, J, np.float64(u), np.float64(v))
        comps = [
            Component("ground", points=_pts(O1=(0, 0), O2=O2), fixed=True),
            _gear("gear1", (0, 0), g1, "B", B1),
            _gear("gear2", O2, g2, "B", B2),
            _link("link1", _pts(B=B1, J=J, P=Pm)),
            _link("link2", _pts(B=B2, J=J)),
        ]
        conns = [Fixed("gear1", free_phase=True), Fixed("gear2", free_phase=True), Driver("gear1", 1.0, 0.0),
                 Phase("gear2", "gear1", ratio=ratio, offset=0.0),
                 _pin("gear1.B", "link1.B"), _pin("gear2.B", "link2.B"), _pin("link1.J", "link2.J")]
        return Assembly(name, comps, conns, [Marker("P", PointRef("link1", "P"))], gravity=GRAVITY)
    return build


# ===== geared slider (link through a swivel on gear 2) =======================================
GSLIDER_NAMES = ("distance", "ground_angle", "crank1", "crank2", "phase2", "length", "u", "v")
GSLIDER_DOC = {
    "distance": "distance between the gear shafts O1 (origin) and O2 (mm)",
    "ground_angle": "direction of O2 seen from O1 (rad)",
    "crank1": "radius of the link's pin B on gear 1 (mm)",
    "crank2": "radius of the swivel Q on gear 2 (mm); the link slides through Q",
    "phase2": "world angle of gear 2's swivel Q in the drawn pose (rad); gear 1's pin is at 0",
    "length": "link length B-E (mm); Q must stay on it",
    "u": "attachment point along B->Q (mm)",
    "v": "attachment point left of B->Q (mm)",
}
GSLIDER_ART = r"""
                       P
                      /
        B============[Q]======E     gear 1 (shaft O1 = origin, driven) carries pin B;
        |             |             gear 2 (shaft O2), alpha2 = ratio * alpha1, carries
      ( O1 )        ( O2 )          swivel Q; the link B-E is pinned at B and slides
                                    through Q (point_on_line Q on line B along B->Q)
"""


def _gslider_geom(P, t, ratio):
    d, phi, r1, r2, th2, L, u, v = _cols(P, GSLIDER_NAMES)
    th = 2 * np.pi * t[None, :]
    B = _polar(r1, th)
    Q = _polar(d, phi) + _polar(r2, th2 + ratio * th)
    return B, Q, L, u, v, th


def _gslider_trace(ratio):
    def trace(P, t):
        B, Q, _, u, v, th = _gslider_geom(P, t, ratio)
        with np.errstate(invalid="ignore", divide="ignore"):
            return _lift(_attach(B, Q, u, v))
    return trace


def _gslider_check(ratio):
    def check(P):
        t = _check_phases()
        B, Q, L, _, _, _ = _gslider_geom(P, t, ratio)
        dist = np.linalg.norm(Q - B, axis=-1)
        lo, hi = dist.min(axis=1), dist.max(axis=1)
        out: list[str | None] = []
        for i in range(len(P)):
            if lo[i] < MIN_SLOT_DISTANCE:
                out.append(f"swivel Q comes within {lo[i]:.2f} mm of pin B (< {MIN_SLOT_DISTANCE} mm): "
                           "the link would spin (unreachable direction)")
            elif hi[i] > L[i, 0] - SLOT_END:
                out.append(f"link too short: Q reaches {hi[i]:.1f} mm from B, link length "
                           f"{L[i, 0]:.1f} mm leaves less than {SLOT_END} mm (unreachable)")
            else:
                out.append(None)
        return out
    return check


def _gslider_build(ratio, name):
    def build(p):
        d, phi, r1, r2, th2, L, u, v = p
        B = np.array([r1, 0.0])
        O2 = d * np.array([np.cos(phi), np.sin(phi)])
        Q = O2 + r2 * np.array([np.cos(th2), np.sin(th2)])
        e = (Q - B) / np.linalg.norm(Q - B)
        g1, g2 = pitch_radii(ratio, d)
        Pm = _attach(B, Q, np.float64(u), np.float64(v))
        comps = [
            Component("ground", points=_pts(O1=(0, 0), O2=O2), fixed=True),
            _gear("gear1", (0, 0), g1, "B", B),
            _gear("gear2", O2, g2, "Q", Q),
            _link("link", _pts(B=B, E=B + L * e, P=Pm), bars=[("B", "E"), ("B", "P")]),
        ]
        conns = [Fixed("gear1", free_phase=True), Fixed("gear2", free_phase=True), Driver("gear1", 1.0, 0.0),
                 Phase("gear2", "gear1", ratio=ratio, offset=0.0), _pin("gear1.B", "link.B"),
                 PointOnLine(PointRef("gear2", "Q"), PointRef("link", "B"), direction=[e[0], e[1], 0.0])]
        return Assembly(name, comps, conns, [Marker("P", PointRef("link", "P"))], gravity=GRAVITY)
    return build


# ===== Theo Jansen's leg =====================================================================
JANSEN_NAMES = tuple("abcdefghijklm")
JANSEN_HOLY = np.array([38.0, 41.5, 39.3, 40.1, 55.8, 39.4, 36.7, 65.7, 49.0, 50.0, 61.9, 7.8, 15.0])
JANSEN_DOC = {
    "a": "horizontal distance crank axis O -> fixed pivot Z (Z is to the left) (mm)",
    "b": "Z-J1 (upper triangle) (mm)", "c": "Z-J2 (mm)", "d": "Z-J3 (upper triangle) (mm)",
    "e": "J1-J3 (upper triangle) (mm)", "f": "J3-J4 (mm)", "g": "J2-J4 (leg triangle) (mm)",
    "h": "J4-F (leg triangle) (mm)", "i": "J2-F (leg triangle) (mm)", "j": "crank pin M - J1 (mm)",
    "k": "crank pin M - J2 (mm)", "l": "vertical distance O -> Z (Z is below) (mm)", "m": "crank radius O-M (mm)",
}
JANSEN_ART = r"""
            J1 -------j------- M          O crank axis (origin, driven), M crank pin (radius m);
           /  \               |m         drawn with the crank along +x (M = (m, 0)).
         e/    \b              O          Z fixed pivot at (-a, -l).  Bar k joins M and J2.
         /      \                         Rigid triangles: "upper" Z-J1-J3 (b, d, e) and
       J3---d----Z                        "leg" J2-J4-F (g, h, i); bars j, k, c, f.
        |         \c                      Branches: J1 above and J2 below the line M-Z,
       f|          \                      J3 outboard (left of Z->J1), J4 below J3->J2,
        |           \                     F below J2->J4.  The foot F is the marker P.
       J4-----g-----J2
          \h       /i
            \     /
               F
"""


def _jansen_geom(P, t):
    a, b, c, d, e, f, g, h, i, j, k, l, m = _cols(P, JANSEN_NAMES)
    th = 2 * np.pi * t[None, :]
    M = _polar(m, th)
    Z = np.broadcast_to(np.concatenate([-a, -l], axis=-1)[:, None, :], M.shape)
    J1, c1 = _intersect(M, j, Z, b, -1.0)   # above M->Z
    J2, c2 = _intersect(M, k, Z, c, +1.0)   # below M->Z
    J3, c3 = _intersect(Z, d, J1, e, +1.0)  # outboard: left of Z->J1
    J4, c4 = _intersect(J3, f, J2, g, -1.0)  # below: right of J3->J2
    F, c5 = _intersect(J2, i, J4, h, +1.0)  # below: left of J2->J4
    return dict(M=M, Z=Z, J1=J1, J2=J2, J3=J3, J4=J4, F=F), [
        ("loop M-J1-Z (j, b)", c1), ("loop M-J2-Z (k, c)", c2), ("triangle Z-J1-J3 (b, d, e)", c3),
        ("loop J3-J4-J2 (f, g)", c4), ("triangle J2-J4-F (g, h, i)", c5)]


def _jansen_trace(P, t):
    pts, _ = _jansen_geom(P, t)
    return _lift(pts["F"])


def _jansen_check(P):
    t = _check_phases()
    _, loops = _jansen_geom(P, t)
    return _margin_reasons(loops, t, JANSEN_MIN_TRANSMISSION)


def _jansen_build(p):
    pts, _ = _jansen_geom(p[None], np.zeros(1))
    q = {k: v[0, 0] for k, v in pts.items()}
    comps = [
        Component("ground", points=_pts(O=(0, 0), Z=q["Z"]), fixed=True),
        _link("crank", _pts(O=(0, 0), M=q["M"])),
        _link("link_j", _pts(M=q["M"], J1=q["J1"])),
        _link("link_k", _pts(M=q["M"], J2=q["J2"])),
        _link("upper", _pts(Z=q["Z"], J1=q["J1"], J3=q["J3"])),
        _link("link_c", _pts(Z=q["Z"], J2=q["J2"])),
        _link("link_f", _pts(J3=q["J3"], J4=q["J4"])),
        _link("leg", _pts(J2=q["J2"], J4=q["J4"], F=q["F"])),
    ]
    conns = [_pin("ground.O", "crank.O"), Driver("crank", 1.0, 0.0),
             _pin("crank.M", "link_j.M"), _pin("crank.M", "link_k.M"),
             _pin("link_j.J1", "upper.J1"), _pin("ground.Z", "upper.Z"), _pin("ground.Z", "link_c.Z"),
             _pin("link_k.J2", "link_c.J2"), _pin("link_c.J2", "leg.J2"),
             _pin("upper.J3", "link_f.J3"), _pin("link_f.J4", "leg.J4")]
    return Assembly("jansen", comps, conns, [Marker("P", PointRef("leg", "F"))], gravity=GRAVITY)
