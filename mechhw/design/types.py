"""Mechanism types as data: a drawn assembly plus the parameters that vary, simulated in batches.

A :class:`ParamType` is an :class:`Assembly` drawn at one parameter set (its template) and
a list of :class:`Parameter` s, each naming what it sets in the drawing:

* ``x``, ``y``: a world coordinate (mm, times ``scale``) of a point at the drawn pose;
* ``radius``, ``angle``: a point in polar form (mm, rad) about a centre point of the same
  component;
* ``length``: the distance (mm) of a point from a base point of the same component; the
  point moves along the drawn direction from the base, or, with two lengths from two
  bases, to the circle-circle intersection on the drawn side;
* ``along``, ``left``: a point's coordinates (mm) in the frame of two points of its
  component (origin at the first, ``along`` towards the second, ``left`` to its left);
* ``ratio``: the ratio of a phase connection (gear pair).

Unnamed coordinates keep their drawn values; a type's default is what its drawing
measures. From a parameter matrix ``P (B, k)`` the local points of every member are built
with numpy, the drawn pose is assembled by the closed-form plan at the drawn driver angle
on the template's branch, and the batch is solved over the cycle: no Assembly per member.
The plan must reach every component (planar, closed-form topology). Masses, centres of
mass and inertias are the template's for every member.

Design margins (``check``), read off the plan's steps for any type, at the simulated
phases: every RRR dyad keeps its transmission angle (between its two links at their
common joint) at least ``min_transmission`` from 0 and pi, every RRP step (a point on a
line) keeps its link at least that far from perpendicular to the line, and every link
sliding through a swivel (RPR) keeps the swivel at least ``min_slot`` mm from its pin and
``slot_end`` mm inside the link's last point on the line. These are the rules the
built-in types' hand-written checks apply (``mechanism_library``), now for every type.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib

import numpy as np

from mechhw.design.assembly import Assembly, Fixed, Phase
from mechhw.design.mechanism_library import (CHECK_STEPS, JANSEN_MIN_TRANSMISSION, MIN_SLOT_DISTANCE, MIN_TRANSMISSION,
                                             SLOT_END)
from mechhw.design.model import Model, Params, compile_assembly
from mechhw.design.plan import PlanRunner, build_plan
from mechhw.design.solver import cycle_phases
from mechhw.errors import AssemblyError

KINDS = ("x", "y", "radius", "angle", "length", "along", "left", "ratio")
_GROUPS = {"x": "xy", "y": "xy", "radius": "polar", "angle": "polar", "length": "length",
           "along": "frame", "left": "frame", "ratio": "ratio"}


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One varying number of a type. ``point`` "comp.point" it places (``ratio``: the two
    components "a/b" of the phase connection); ``refs`` the reference points (``radius``,
    ``angle``: the centre; ``length``: the base; ``along``, ``left``: the two frame points)."""

    name: str
    kind: str
    point: str
    refs: tuple[str, ...] = ()
    lower: float = -np.inf
    upper: float = np.inf
    scale: float = 1.0
    doc: str = ""


@dataclasses.dataclass
class TypeResult:
    """B members of one type over a cycle; members that do not assemble are NaN.

    ``markers (B, T, M, 3)`` mm, ``states (B, T, N, 3)`` planar (x, y, alpha) mm and rad (a
    type is planar: z and the tilts stay as drawn), ``ok (B,)`` bool,
    ``phases (T,)`` revolutions; ``failures``: per member None or the reason (with
    ``check``: a design margin too).
    """

    model: Model
    phases: np.ndarray
    markers: np.ndarray
    states: np.ndarray
    ok: np.ndarray
    failures: list

    def marker(self, name: str) -> np.ndarray:
        """(B, T, 3) mm: the path of marker ``name`` for every member."""
        return self.markers[:, :, self.model.marker_names.index(name)]

    def state(self, component: str) -> np.ndarray:
        """(B, T, 3) (x, y, alpha) mm and rad of ``component`` for every member."""
        return self.states[:, :, self.model.comp_names.index(component)]


class ParamType:
    """A mechanism type defined by a drawn assembly and its varying parameters."""

    def __init__(self, name: str, assembly: Assembly, parameters: list[Parameter], marker: str | None = None,
                 description: str = "", min_transmission: float = MIN_TRANSMISSION, min_slot: float = MIN_SLOT_DISTANCE,
                 slot_end: float = SLOT_END, source: str = ""):
        self.name, self.assembly, self.description = name, assembly, description
        self.min_transmission, self.min_slot, self.slot_end = float(min_transmission), float(min_slot), float(slot_end)
        self.source = source  # the type file's text for a file-defined type ("" for a built-in)
        self.parameters = tuple(parameters)
        self.model = compile_assembly(assembly)
        m = self.model
        self.marker = marker or (m.marker_names[0] if m.marker_names else None)
        if self.marker not in m.marker_names:
            raise AssemblyError(f"type {name}: no marker {self.marker!r} (markers: {', '.join(m.marker_names)})")
        if not m.planar:
            raise AssemblyError(f"type {name}: the drawing is not planar; types need the closed-form plan")
        self.plan = build_plan(m)
        if not self.plan.complete:
            left = [m.comp_names[c] for c in np.flatnonzero(~self.plan.known)]
            raise AssemblyError(f"type {name}: the closed-form plan cannot place {', '.join(left)}")
        self.runner = PlanRunner(m, self.plan)
        self.signs = self.runner.branch_signs(m.params)  # (1, nsteps): the drawn branch
        self.param_names = tuple(p.name for p in self.parameters)
        if len(set(self.param_names)) != len(self.param_names):
            raise AssemblyError(f"type {name}: two parameters share a name")
        self.lower = np.array([p.lower for p in self.parameters], float)
        self.upper = np.array([p.upper for p in self.parameters], float)
        self._local, self._order = self._template_points()
        self._shafts = self._find_shafts()
        self.default = self._measure()
        self._margin_steps = [(st.kind, st.comps, st.args) for st in self.plan.steps
                              if st.kind in ("dyad", "rrp", "rpr")]
        self.anchor = self._find_anchor()

    @property
    def digest(self) -> str:
        """sha256 (hex) of the type file's text ("" for a built-in type)."""
        return hashlib.sha256(self.source.encode()).hexdigest() if self.source else ""

    def _find_anchor(self) -> np.ndarray:
        """World xy (2,) mm of the input's axis in the drawing: the shaft of a driven gear, or
        the fixed point the driven component is pinned to (the metric's anchor)."""
        m = self.model
        c = int(m.drv_comp[0]) if len(m.drv_comp) else -1
        for i, fc in enumerate(m.fx_comp):
            if int(fc) == c and m.fx_free_phase[i]:
                return m.params.fx_state[0, i, :2].copy()
        fixed = {int(fc) for i, fc in enumerate(m.fx_comp) if not m.fx_free_phase[i]}
        S0 = m.params.state0[0]
        for a, b in zip(m.pin_a, m.pin_b):
            for x, y in ((a, b), (b, a)):
                if m.point_comp[x] == c and int(m.point_comp[y]) in fixed:
                    k = int(m.point_comp[y])
                    return S0[k, :2] + _rot2(m.params.points[0, y, :2], S0[k, 5])
        return np.zeros(2)

    @property
    def nparams(self) -> int:
        return len(self.parameters)

    # ----- set-up (once per type) -----------------------------------------------------
    def _template_points(self):
        """Drawn local xy (2,) of every component point, and the points in build order."""
        local = {f"{c.name}.{k}": np.asarray(v, float)[:2].copy() for c in self.assembly.components
                 for k, v in c.points.items()}
        by_point: dict[str, list[Parameter]] = {}
        for p in self.parameters:
            if p.kind not in KINDS:
                raise AssemblyError(f"type {self.name}: parameter {p.name}: unknown kind {p.kind!r}")
            if p.kind == "ratio":
                continue
            for q in (p.point,) + p.refs:
                if q not in local:
                    raise AssemblyError(f"type {self.name}: parameter {p.name}: no point {q!r}")
                if q.split(".")[0] != p.point.split(".")[0]:
                    raise AssemblyError(f"type {self.name}: parameter {p.name}: {q} is not on component "
                                        f"{p.point.split('.')[0]}")
            by_point.setdefault(p.point, []).append(p)
        for q, ps in by_point.items():
            groups = {_GROUPS[p.kind] for p in ps}
            if len(groups) > 1:
                raise AssemblyError(f"type {self.name}: point {q} is set by parameters of different kinds "
                                    f"({', '.join(p.name for p in ps)})")
            g = groups.pop()
            if (g == "length" and len(ps) > 2) or (g != "length" and len({p.kind for p in ps}) != len(ps)):
                raise AssemblyError(f"type {self.name}: point {q} is over-determined by {', '.join(p.name for p in ps)}")
        order, done = [], set()

        def visit(q, stack=()):
            if q in done or q not in by_point:
                return
            if q in stack:
                raise AssemblyError(f"type {self.name}: parameters refer to each other in a cycle at {q}")
            for p in by_point[q]:
                for r in p.refs:
                    visit(r, stack + (q,))
            done.add(q)
            order.append((q, by_point[q]))

        for q in by_point:
            visit(q)
        return local, order

    def _find_shafts(self) -> list[tuple[int, int, str]]:
        """(fixed connection, component, point) for each body held at a point that a
        parameter moves: a gear whose shaft sits on a ground point."""
        m = self.model
        moved = {q for q, _ in self._order}
        fixed = {c.name for c in self.assembly.components if c.fixed}
        out = []
        for i, c in enumerate(m.fx_comp):
            pos = m.params.fx_state[0, i, :2]
            for q in moved:
                comp = q.split(".")[0]
                if comp in fixed and comp != m.comp_names[c] and np.allclose(self._local[q], pos, atol=1e-9):
                    out.append((i, int(c), q))
                    break
        return out

    def _measure(self) -> np.ndarray:
        """The default: every parameter as the drawing measures it."""
        loc = self._local
        out = []
        for p in self.parameters:
            q = loc.get(p.point)
            if p.kind == "ratio":
                out.append(float(self.model.params.ph_ratio[0, self._phase_index(p)]))
            elif p.kind in ("x", "y"):
                out.append(q["xy".index(p.kind)] / p.scale)
            elif p.kind in ("radius", "angle"):
                d = q - loc[p.refs[0]]
                out.append(float(np.hypot(*d)) if p.kind == "radius" else float(np.arctan2(d[1], d[0])))
            elif p.kind == "length":
                out.append(float(np.hypot(*(q - loc[p.refs[0]]))))
            else:
                u, v = _frame_coords(loc[p.refs[0]], loc[p.refs[1]], q)
                out.append(u if p.kind == "along" else v)
        return np.array(out, float)

    def _phase_index(self, p: Parameter) -> int:
        m = self.model
        a, _, b = p.point.partition("/")
        for k, (x, y) in enumerate(zip(m.ph_a, m.ph_b)):
            if {m.comp_names[x], m.comp_names[y]} == {a, b}:
                return k
        raise AssemblyError(f"type {self.name}: parameter {p.name}: no phase connection between {a} and {b}")

    # ----- from a parameter matrix -------------------------------------------------------
    def points(self, P: np.ndarray) -> dict[str, np.ndarray]:
        """Local xy (B, 2) mm of every component point for parameter rows P (B, k)."""
        B = len(P)
        pts = {k: np.broadcast_to(v, (B, 2)) for k, v in self._local.items()}
        col = {p.name: i for i, p in enumerate(self.parameters)}
        for q, ps in self._order:
            t = self._local[q]
            kind = _GROUPS[ps[0].kind]
            if kind == "xy":
                new = np.array(pts[q], float)
                for p in ps:
                    new[:, "xy".index(p.kind)] = p.scale * P[:, col[p.name]]
            elif kind == "polar":
                c0 = self._local[ps[0].refs[0]]
                r, a = np.hypot(*(t - c0)), np.arctan2(*(t - c0)[::-1])
                r = np.full(B, r)
                a = np.full(B, a)
                for p in ps:
                    if p.kind == "radius":
                        r = P[:, col[p.name]]
                    else:
                        a = P[:, col[p.name]]
                new = pts[ps[0].refs[0]] + np.stack([r * np.cos(a), r * np.sin(a)], -1)
            elif kind == "length" and len(ps) == 1:
                base = ps[0].refs[0]
                e = (t - self._local[base]) / np.hypot(*(t - self._local[base]))
                new = pts[base] + P[:, col[ps[0].name], None] * e
            elif kind == "length":
                (p1, b1), (p2, b2) = ((p, p.refs[0]) for p in ps)
                side = _cross(self._local[b2] - self._local[b1], t - self._local[b1])
                new = _circles(pts[b1], P[:, col[p1.name]], pts[b2], P[:, col[p2.name]], 1.0 if side >= 0 else -1.0)
            else:
                f0, f1 = ps[0].refs
                u, v = _frame_coords(self._local[f0], self._local[f1], t)
                u, v = np.full(B, u), np.full(B, v)
                for p in ps:
                    if p.kind == "along":
                        u = P[:, col[p.name]]
                    else:
                        v = P[:, col[p.name]]
                e = pts[f1] - pts[f0]
                e = e / np.linalg.norm(e, axis=-1, keepdims=True)
                new = pts[f0] + u[:, None] * e + v[:, None] * np.stack([-e[:, 1], e[:, 0]], -1)
            pts[q] = new
        return pts

    def params(self, P) -> tuple[Params, np.ndarray]:
        """Compiled parameters (batch B) of rows P (B, k), and (B,) bool: drawn pose assembles."""
        return self._params(P)[:2]

    def _params(self, P):
        """``params`` and the local points (``points``) they were made from."""
        P = np.atleast_2d(np.asarray(P, float))
        if P.ndim != 2 or P.shape[1] != self.nparams:
            raise ValueError(f"{self.name}: want parameters of shape (B, {self.nparams}) in the order "
                             f"{', '.join(self.param_names)}; got {P.shape}")
        m, B = self.model, len(P)
        pts = self.points(P)
        base = m.params
        fields = {f.name: np.repeat(getattr(base, f.name), B, axis=0) for f in dataclasses.fields(Params)}
        fields["points"][..., :2] = np.stack([pts[n] for n in m.point_names], axis=1)
        for i, p in enumerate(self.parameters):
            if p.kind == "ratio":
                fields["ph_ratio"][:, self._phase_index(p)] = P[:, i]
        for i, c, q in self._shafts:  # a body on a shaft moves with the shaft's point
            fields["fx_state"][:, i, :2] = fields["state0"][:, c, :2] = pts[q]
        p = Params(**fields)
        th = p.state0[:, m.drv_comp, 5][:, None]  # the drawn driver angles
        r = self.runner.run(p, th, np.repeat(self.signs, B, axis=0), spatial=True)
        p.state0 = r.states[:, 0]
        return p, ~r.bad[:, 0] & np.all(np.isfinite(p.state0), axis=(1, 2)), pts

    def simulate(self, P, steps: int = 100, check: bool = False, allowance=(0.0, 0.0)) -> TypeResult:
        """Every row of P (B, k) over ``steps`` phases k/steps; failed members are NaN.

        Runs the model's closed-form plan (the same compiled program ``solver.solve`` runs
        for planar models) from the drawn pose over the cycle, with every constraint row
        checked to the solver's tolerance (1e-9 x the member's size). ``check``: a member
        outside its bounds or breaking a design margin (module docstring) at one of the
        phases fails too, with the reason; ``allowance`` (rad, mm) tightens the margins by
        that much (for few phases: what may happen between two samples).
        """
        P = np.atleast_2d(np.asarray(P, float))
        p, ok, pts = self._params(P)
        m = self.model
        t = cycle_phases(steps)
        th = p.drv_offset[:, None, :] + p.drv_ratio[:, None, :] * (2 * np.pi) * t[None, :, None]
        th = np.concatenate([p.state0[:, m.drv_comp, 5][:, None], th], axis=1)  # drawn pose first
        signs = np.repeat(self.signs, len(p.points), axis=0)
        r = self.runner.run(p, th, signs, unwrap=steps >= 8, residual=True, markers=True)
        size = np.maximum(1.0, np.maximum(np.abs(p.points).max(axis=(1, 2)), np.abs(p.state0[..., :3]).max(axis=(1, 2))))
        bad = r.bad | ~(r.residual <= 1e-9 * size[:, None])
        ok &= ~bad.any(axis=1)
        failures = [None] * len(ok)
        for b in np.flatnonzero(~ok):
            k = int(np.argmax(bad[b]))
            failures[b] = ("the drawn pose cannot be assembled" if k == 0 else
                           f"cannot assemble at phase {t[k - 1]:.4f} rev")
        states, markers = r.states[:, 1:], r.markers[:, 1:]
        if check:
            for b, why in enumerate(self._margins(P, p, pts, states, t, allowance)):
                if ok[b] and why is not None:
                    ok[b], failures[b] = False, why
        states[~ok] = np.nan
        markers[~ok] = np.nan
        return TypeResult(m.with_params(p), t, markers, states, ok, failures)

    def check_batch(self, P, steps: int = CHECK_STEPS) -> list[str | None]:
        """Per row of P (B, k): None if it assembles and keeps every design margin at the
        ``steps`` phases k/steps, else the reason (the general form of a built-in type's
        hand-written check, at the same phases by default)."""
        return self.simulate(P, steps, check=True).failures

    def check(self, p, steps: int = CHECK_STEPS) -> str | None:
        """:meth:`check_batch` of one parameter vector (k,)."""
        return self.check_batch(np.asarray(p, float)[None], steps)[0]

    def _margins(self, P, p: Params, pts: dict, states, t, allowance=(0.0, 0.0)) -> list[str | None]:
        """The first broken bound or design margin per member (None: all kept).

        P (B, k); p the members' compiled parameters; pts their local points (``points``);
        states (B, T, N, 3) mm, rad at phases t (T,); the margins tightened by ``allowance``
        (rad, mm), the reasons worded with the margins themselves."""
        m = self.model
        B = len(P)
        out: list[str | None] = [None] * B
        outside = (P < self.lower) | (P > self.upper)
        for b in np.flatnonzero(outside.any(axis=1)):
            j = int(np.argmax(outside[b]))
            out[b] = (f"parameter {self.param_names[j]} = {P[b, j]:.4g} outside its bounds "
                      f"[{self.lower[j]:.4g}, {self.upper[j]:.4g}]")
        lim = np.cos(min(self.min_transmission + allowance[0], np.pi / 2))
        deg = np.degrees(self.min_transmission)
        min_slot, slot_end = self.min_slot + allowance[1], self.slot_end + allowance[1]

        def world(idx):  # (B, T, 2) world xy of model point idx
            c = m.point_comp[idx]
            return states[:, :, c, :2] + _rot2(p.points[:, None, idx, :2], states[:, :, c, 2])

        def report(fail, value, label):
            for b in np.flatnonzero(fail.any(axis=1)):
                if out[b] is None:
                    k = int(np.argmax(fail[b]))
                    out[b] = label(value[b, k]) + f" at phase {t[k]:.3f} rev"

        names = m.point_names
        with np.errstate(invalid="ignore", divide="ignore"):
            for kind, comps, args in self._margin_steps:
                if kind == "dyad":
                    a_, _, b_, _, joint, _ = args
                    C = world(joint)
                    u, v = C - world(a_), C - world(b_)
                    c = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
                    report(~(np.abs(c) <= lim), np.degrees(np.arccos(np.clip(np.abs(c), 0, 1))),
                           lambda a, j=names[joint]: f"transmission angle at {j} reaches {a:.1f} deg, below {deg:.0f} deg "
                                                     "(near a dead point)")
                elif kind == "rrp":
                    x, _, pa, k = args
                    i = comps[0]
                    e = world(pa) - world(x)
                    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
                    lc = m.point_comp[m.pol_b[k]]
                    D = _rot2(p.pol_dir[:, None, k, :2], states[:, :, lc, 2])
                    c = np.abs(_cross(e, D))
                    report(~(c <= lim), np.degrees(np.arccos(np.clip(c, 0, 1))),
                           lambda a, j=names[pa]: f"transmission angle at {j} reaches {a:.1f} deg, below {deg:.0f} deg "
                                                  "(near a dead point)")
                else:  # rpr: link i pinned at x slides through swivel pa along its line (pol_b[k], pol_dir[k])
                    x, _, pa, k = args
                    i = comps[0]
                    D = _rot2(p.pol_dir[:, None, k, :2], states[:, :, i, 2])
                    s = np.sum((world(pa) - world(x)) * D, -1)  # (B, T) swivel along the line from the pin
                    sgn = np.where(s[:, :1] >= 0, 1.0, -1.0)
                    s = sgn * s
                    own = [q for q in self._local if q.split(".")[0] == m.comp_names[i]]
                    loc = np.stack([pts[q] for q in own], 1) - p.points[:, x, None, :2]  # (B, n, 2) local, from the pin
                    d = p.pol_dir[:, k, :2]
                    along = sgn[:, 0, None] * np.sum(loc * d[:, None], -1)
                    on = np.abs(_cross(loc, d[:, None])) <= 1e-9 * np.maximum(1.0, np.abs(loc).max(axis=(1, 2)))[:, None]
                    reach = np.where(on, along, 0.0).max(axis=1)  # (B,) the link's last point on the line
                    report(~(s >= min_slot), s, lambda a, j=names[pa], q=names[x]:
                           f"swivel {j} comes within {a:.2f} mm of pin {q} (< {self.min_slot:g} mm)")
                    report(~(s <= reach[:, None] - slot_end), s, lambda a, j=names[pa]:
                           f"link too short: swivel {j} reaches {a:.1f} mm along it, leaving less than "
                           f"{self.slot_end:g} mm")
        return out

    def trace_batch(self, P, t) -> np.ndarray:
        """Marker ``self.marker`` (B, n, 3) mm of rows P (B, k) at phases t (n,) rev; NaN rows
        for members that do not assemble (no margins checked)."""
        P = np.atleast_2d(np.asarray(P, float))
        t = np.asarray(t, float)
        p, ok = self.params(P)
        m = self.model
        th = p.drv_offset[:, None, :] + p.drv_ratio[:, None, :] * (2 * np.pi) * t[None, :, None]
        r = self.runner.run(p, th, np.repeat(self.signs, len(P), axis=0), residual=True, markers=True)
        size = np.maximum(1.0, np.abs(p.points).max(axis=(1, 2)))
        ok &= ~(r.bad | ~(r.residual <= 1e-9 * size[:, None])).any(axis=1)
        out = r.markers[:, :, m.marker_names.index(self.marker)].copy()
        out[~ok] = np.nan
        return out

    def build(self, p) -> Assembly:
        """The Assembly of parameters p (k,) at its drawn pose (the template's branch): its
        points, the poses the plan assembles, shaft positions and gear ratios; AssemblyError
        if the drawn pose does not assemble."""
        p = np.asarray(p, float)
        pts = self.points(p[None])
        cp, ok = self.params(p[None])
        if not ok[0]:
            raise AssemblyError(f"{self.name}: the drawn pose cannot be assembled")
        asm = copy.deepcopy(self.assembly)
        m = self.model
        for c in asm.components:
            for k in c.points:
                c.points[k] = np.asarray(c.points[k], float).copy()
                c.points[k][:2] = pts[f"{c.name}.{k}"][0]
            s = cp.state0[0, m.comp_names.index(c.name)]
            c.position = np.array([s[0], s[1], c.position[2]])
            c.euler = np.array([c.euler[0], c.euler[1], s[5]])
            c.com = None if c.com is None else np.asarray(c.com, float).copy()
        fx = {m.comp_names[int(m.fx_comp[i])]: i for i, _, _ in self._shafts}
        for conn in asm.connections:
            if isinstance(conn, Fixed) and conn.state is not None and conn.component in fx:
                conn.state = np.asarray(conn.state, float).copy()
                conn.state[:2] = cp.fx_state[0, fx[conn.component], :2]
        for i, q in enumerate(self.parameters):
            if q.kind == "ratio":
                a, _, b = q.point.partition("/")
                for conn in asm.connections:
                    if isinstance(conn, Phase) and {conn.a, conn.b} == {a, b}:
                        conn.ratio = float(p[i])
        return asm


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _rot2(v, ang):
    """2-vectors v (..., 2) rotated by angles ang (...) rad."""
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _frame_coords(f0, f1, q):
    e = (f1 - f0) / np.hypot(*(f1 - f0))
    d = q - f0
    return float(d @ e), float(_cross(e, d))


def _circles(p1, r1, p2, r2, sign):
    """Circle (p1 (B, 2), r1 (B,)) with circle (p2, r2): the point left (+1) or right (-1) of p1->p2."""
    dv = p2 - p1
    d = np.linalg.norm(dv, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = (r1**2 - r2**2 + d**2) / (2 * d)
        h = np.sqrt(r1**2 - a**2)
        e = dv / d[:, None]
    return p1 + a[:, None] * e + sign * h[:, None] * np.stack([-e[:, 1], e[:, 0]], -1)


# ----- the built-in types through the same path -----------------------------------------
def _L(name, point, base, doc=""):
    return Parameter(name, "length", point, (base,), doc=doc)


_BUILTIN = {
    "fourbar": lambda: [
        _L("crank", "crank.B", "crank.A"), _L("coupler", "coupler.C", "coupler.B"),
        _L("rocker", "rocker.C", "rocker.D"),
        Parameter("ground", "radius", "ground.D", ("ground.A",)),
        Parameter("ground_angle", "angle", "ground.D", ("ground.A",)),
        Parameter("u", "along", "coupler.P", ("coupler.B", "coupler.C")),
        Parameter("v", "left", "coupler.P", ("coupler.B", "coupler.C"))],
    "crank_slider": None,  # its offset and line angle move a line, not a point: closed form only
    "jansen": lambda: [
        Parameter("a", "x", "ground.Z", scale=-1.0), _L("b", "upper.J1", "upper.Z"), _L("c", "link_c.J2", "link_c.Z"),
        _L("d", "upper.J3", "upper.Z"), _L("e", "upper.J3", "upper.J1"), _L("f", "link_f.J4", "link_f.J3"),
        _L("g", "leg.J4", "leg.J2"), _L("h", "leg.F", "leg.J4"), _L("i", "leg.F", "leg.J2"),
        _L("j", "link_j.J1", "link_j.M"), _L("k", "link_k.J2", "link_k.M"),
        Parameter("l", "y", "ground.Z", scale=-1.0), _L("m", "crank.M", "crank.O")],
}
for _r in ("r-2", "r-1", "r1", "r2"):
    _BUILTIN[f"geared_fivebar_{_r}"] = lambda: [
        Parameter("distance", "radius", "ground.O2", ("ground.O1",)),
        Parameter("ground_angle", "angle", "ground.O2", ("ground.O1",)),
        Parameter("crank1", "radius", "gear1.B", ("gear1.O",)), Parameter("crank2", "radius", "gear2.B", ("gear2.O",)),
        Parameter("phase2", "angle", "gear2.B", ("gear2.O",)),
        _L("link1", "link1.J", "link1.B"), _L("link2", "link2.J", "link2.B"),
        Parameter("u", "along", "link1.P", ("link1.B", "link1.J")),
        Parameter("v", "left", "link1.P", ("link1.B", "link1.J"))]
    _BUILTIN[f"geared_slider_{_r}"] = lambda: [
        Parameter("distance", "radius", "ground.O2", ("ground.O1",)),
        Parameter("ground_angle", "angle", "ground.O2", ("ground.O1",)),
        Parameter("crank1", "radius", "gear1.B", ("gear1.O",)), Parameter("crank2", "radius", "gear2.Q", ("gear2.O",)),
        Parameter("phase2", "angle", "gear2.Q", ("gear2.O",)), _L("length", "link.E", "link.B"),
        Parameter("u", "along", "link.P", ("link.B", "link.E")),
        Parameter("v", "left", "link.P", ("link.B", "link.E"))]


@functools.lru_cache(maxsize=None)
def builtin(name: str) -> ParamType:
    """The built-in mechanism type ``name`` (``mechanisms.get``) as a ParamType, drawn at its
    default; its parameters are the mechanism type's, in the same order and bounds."""
    from mechhw.design import mechanisms

    mt = mechanisms.get(name)
    make = _BUILTIN.get(mt.name)
    if make is None:
        raise KeyError(f"mechanism type {mt.name!r} has no data definition (its geometry is closed form only); "
                       f"types with one: {', '.join(k for k, v in _BUILTIN.items() if v)}")
    params = [dataclasses.replace(p, lower=lo, upper=hi, doc=mt.doc.get(p.name, ""))
              for p, lo, hi in zip(make(), mt.lower, mt.upper)]
    if tuple(p.name for p in params) != mt.param_names:
        raise AssertionError(f"{mt.name}: data parameters out of step with the mechanism type")
    return ParamType(mt.name, mt.build(mt.default), params, marker=mt.marker, description=mt.description,
                     min_transmission=JANSEN_MIN_TRANSMISSION if mt.name == "jansen" else MIN_TRANSMISSION)


_REGISTERED: dict[str, ParamType] = {}


def register(typ: ParamType) -> ParamType:
    """Make a file-defined type known by its name (``get``, ``mechanisms.get``); the same
    definition twice is fine, another definition under a known name is refused."""
    from mechhw.design import mechanisms

    if typ.name in mechanisms.TYPES or typ.name in mechanisms.ALIASES:
        raise AssemblyError(f"type {typ.name}: the name of a built-in type; give the file's [type] another name")
    old = _REGISTERED.get(typ.name)
    if old is not None and old.digest != typ.digest:
        raise AssemblyError(f"type {typ.name}: another definition of this name is already in use "
                            f"(sha256 {old.digest[:12]} against {typ.digest[:12]})")
    if old is None:
        _REGISTERED[typ.name] = typ
        mechanisms._FILE_TYPES.pop(typ.name, None)
    return _REGISTERED[typ.name]


def get(type_or_name) -> ParamType:
    """A ParamType as is, a registered file-defined type by name, or a built-in type by name."""
    if isinstance(type_or_name, ParamType):
        return type_or_name
    return _REGISTERED[type_or_name] if type_or_name in _REGISTERED else builtin(type_or_name)


def simulate_type(type_or_name, params, steps: int = 100) -> TypeResult:
    """Simulate B members of a type at once: ``params (B, k)`` in the type's parameter order
    (mm, rad) over ``steps`` phases. Returns markers (B, T, M, 3) mm, states (B, T, N, 6) and
    ``ok (B,)``; a member that does not assemble is NaN and ``ok`` False, never raised."""
    return get(type_or_name).simulate(params, steps)
