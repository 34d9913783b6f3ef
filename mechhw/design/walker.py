"""A many-legged walker: Jansen legs on one input, through a gear train of idlers.

The size of the paper's largest characters (EMA Gallop: 93 components, 122 connections),
built from the mechanism library so it is a real, assemblable mechanism: used by the
solver benchmarks and the large-assembly tests.
"""

from __future__ import annotations

import numpy as np

from mechhw.design import mechanisms
from mechhw.design.assembly import Assembly, Component, Driver, Fixed, Marker, Phase, PointRef
from mechhw.design.kinds import DRIVER, kind_of


def walker(n_legs: int = 12, idlers: int = 4, spacing: float = 160.0, jitter: float = 0.02, seed: int = 0) -> Assembly:
    """``n_legs`` Jansen legs side by side, each crank geared 1:1 to one of ``idlers`` idler
    gears, all idlers driven by one input gear. Leg k uses holy numbers perturbed by up to
    ``jitter`` (relative, seeded) so the legs differ. Markers: every foot (``F0``, ``F1``, ...).
    """
    jansen = mechanisms.get("jansen")
    rng = np.random.default_rng(seed)
    ground_pts: dict[str, np.ndarray] = {}
    comps: list[Component] = []
    conns: list = []
    markers: list[Marker] = []
    per_idler = -(-n_legs // idlers)
    for k in range(n_legs):
        p = jansen.default * (1 + rng.uniform(-jitter, jitter, len(jansen.default)))
        while jansen.check(p) is not None:
            p = jansen.default * (1 + rng.uniform(-jitter, jitter, len(jansen.default)))
        leg = jansen.build(p)
        shift = np.array([k * spacing, 0.0, 0.0])
        names = {c.name: f"{c.name}{k}" for c in leg.components if c.name != "ground"}
        for c in leg.components:
            pts = {n: v + shift for n, v in c.points.items()}
            if c.name == "ground":
                ground_pts.update({f"{n}{k}": v for n, v in pts.items()})
                continue
            comps.append(Component(names[c.name], pts, mass=c.mass, com=None if c.com is None else c.com + shift,
                                   inertia=c.inertia))

        def ref(r: PointRef) -> PointRef:
            if r.component == "ground":
                return PointRef("ground", f"{r.point}{k}")
            return PointRef(names[r.component], r.point)

        for c in leg.connections:
            if kind_of(c) is DRIVER:  # each leg's crank turns with its idler
                conns.append(Phase(names[c.component], f"idler{k // per_idler}", ratio=1.0))
            else:
                conns.append(kind_of(c).rename(c, ref, lambda n: n if n == "ground" else names[n]))
        markers += [Marker(f"F{k}", ref(m.point)) for m in leg.markers]
    centre = (n_legs - 1) * spacing / 2
    comps.insert(0, Component("ground", ground_pts, fixed=True))
    comps.insert(1, Component("input", {"O": [0.0, 0.0, 0.0]}, position=[centre, -150.0, 0.0], mass=0.02))
    conns.append(Fixed("input", free_phase=True))
    conns.append(Driver("input", 1.0))
    for i in range(idlers):
        x = (i * per_idler + (per_idler - 1) / 2) * spacing
        comps.insert(2 + i, Component(f"idler{i}", {"O": [0.0, 0.0, 0.0]}, position=[x, -100.0, 0.0], mass=0.01))
        conns.append(Fixed(f"idler{i}", free_phase=True))
        conns.append(Phase(f"idler{i}", "input", ratio=-1.0))
    return Assembly(f"walker-{n_legs}", comps, conns, markers, gravity=np.array([0.0, -9.81, 0.0]))
