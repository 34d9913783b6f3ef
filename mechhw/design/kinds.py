"""One table entry per connection kind: everything the rest of the code needs to know about it.

``KINDS`` maps the file name of a kind (``type = "pin"``) to its entry, in the order the
constraint rows are laid out. An entry holds, for its kind:

* the user dataclass (``mechhw.design.assembly``), a message label, the components it joins,
  how it is renamed (assemblies merged from parts) and how its phase offset follows a
  placement (``placement.place_assembly``);
* its assembly-file keys, reader (through ``mechhw.files.assembly``'s typed reader) and
  writer (to a plain dict for tomli-w);
* compilation into ``Model`` index arrays and batched ``Params`` arrays, and its part of the
  drawn-pose planarity test;
* its rows and analytic Jacobians in both forms of ``constraints`` (planar (x, y, alpha) and
  spatial (T, gamma, beta, alpha)): a fixed sparsity pattern plus values (B, nnz).

The closed-form plan (``plan``) reads the index arrays named in each entry's ``model_fields``
and ``param_fields``. A new kind (a gear pair, a bevel pair) is a new entry here, its
dataclass, and the arrays it names added to ``Model`` and ``Params``; nothing else switches
on kinds except the plan, which must learn it too. Lengths mm, angles rad inside,
degrees in files.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mechhw.design.assembly import Z_AXIS, Driver, Fixed, Phase, Pin, PointOnLine


@dataclasses.dataclass
class Block:
    """A kind's rows in one form: pattern relative to the block's first row, one label per row."""

    rows: np.ndarray  # (nnz,) int
    cols: np.ndarray  # (nnz,) int
    labels: list[str]  # (m,)
    data: dict = dataclasses.field(default_factory=dict)  # kind-specific index arrays

    @property
    def m(self) -> int:
        return len(self.labels)


def _cat(xs) -> np.ndarray:
    return np.concatenate([np.asarray(x, int).ravel() for x in xs]) if xs else np.zeros(0, int)


def _ints(xs) -> np.ndarray:
    return np.asarray(xs, dtype=int)


def _floats(xs, shape) -> np.ndarray:
    return np.asarray(xs, dtype=float).reshape((1,) + shape)


def _is_z(v) -> bool:
    return bool(np.array_equal(np.asarray(v, float), np.asarray(Z_AXIS)))


def _rep(labels, n) -> list[str]:
    return [lab for lab in labels for _ in range(n)]


class Kind:
    """The interface of a table entry (see the module docstring); one instance per kind."""

    name: str
    cls: type
    keys: frozenset  # assembly-file keys, "type" included
    model_fields: tuple = ()
    param_fields: tuple = ()

    # --- user model -----------------------------------------------------------------------
    def components(self, conn) -> tuple[str, ...]:
        """Names of the components the connection joins."""
        raise NotImplementedError

    def label(self, conn, k: int) -> str:
        """A short name for messages: ``pin#2 crank.B-coupler.B``, ``driver#5 crank``."""
        return f"{self.name}#{k} " + "-".join(self.components(conn))

    def rename(self, conn, point, comp):
        """A copy with point references mapped by ``point(PointRef)`` and component names by ``comp(str)``."""
        raise NotImplementedError

    def rephase(self, conn, dalpha: dict, shift: float):
        """A copy whose phase offset absorbs constant changes ``dalpha`` (rad, per component) of
        the phases of its components, driven ``shift`` input revolutions ahead."""
        return dataclasses.replace(conn)

    # --- files ----------------------------------------------------------------------------
    def read(self, r, table: dict, where: str, point_ref, comp_ref):
        """The connection from its file table (``r``: the typed reader; errors name ``where``)."""
        raise NotImplementedError

    def write(self, conn, k: int) -> dict:
        """The connection's file table (file units); ValueError if the format cannot say it."""
        raise NotImplementedError

    # --- compilation ----------------------------------------------------------------------
    def compile(self, conn, cx, label: str):
        """An entry (tuple) of indices and numbers, through ``cx`` (point/component lookups)."""
        raise NotImplementedError

    def spatial_rows(self, entry) -> int:
        raise NotImplementedError

    def arrays(self, entries: list) -> tuple[dict, dict]:
        """Model fields and Params fields (batch 1) of this kind's entries, in compile order."""
        raise NotImplementedError

    def planar_ok(self, model, p, z) -> bool:
        """Whether this kind allows the planar form (p: Params, z (B, P) drawn world heights)."""
        return True

    def count(self, model) -> int:
        return len(getattr(model, self.model_fields[0]))

    # --- rows: a Block (pattern, labels) per form, and C (B, m_k) with Jacobian values ----
    def planar_block(self, model, labels) -> Block:
        raise NotImplementedError

    def planar_eval(self, ev, blk: Block):
        """(C (B, m_k), [values (B, k) in pattern order]) at planar states ``ev.S`` (B, N, 3)."""
        raise NotImplementedError

    def spatial_block(self, model, labels) -> Block:
        raise NotImplementedError

    def spatial_eval(self, ev, blk: Block):
        """(C (B, m_k), [values]) at charted spatial states ``ev.S`` (B, N, 6)."""
        raise NotImplementedError


# ----- pin and point on line: two points ----------------------------------------------------------
class _TwoPoints(Kind):
    def components(self, conn):
        return (conn.a.component, conn.b.component)

    def label(self, conn, k):
        a, b = conn.a, conn.b
        return f"{self.name}#{k} {a.component}.{a.point}-{b.component}.{b.point}"

    def _points(self, conn, cx, label):
        pa, pb = cx.pref(conn.a, label), cx.pref(conn.b, label)
        if cx.point_comp[pa] == cx.point_comp[pb]:
            cx.fail(f"{label}: connects component '{conn.a.component}' to itself")
        return pa, pb


class PinKind(_TwoPoints):
    """Hinge: the two points coincide and the two local axes align (6 rows, 5 DOF)."""

    name, cls = "pin", Pin
    keys = frozenset({"type", "a", "b", "axis"})
    model_fields, param_fields = ("pin_a", "pin_b"), ("pin_axis",)

    def rename(self, conn, point, comp):
        return Pin(point(conn.a), point(conn.b), conn.axis.copy())

    def read(self, r, c, w, point_ref, comp_ref):
        return Pin(point_ref(c, "a", f"{w}.a"), point_ref(c, "b", f"{w}.b"),
                   axis=r.vector(c, "axis", f"{w}.axis", default=[0, 0, 1], nonzero=True))

    def write(self, conn, k):
        out = {"type": "pin", "a": str(conn.a), "b": str(conn.b)}
        if not _is_z(conn.axis):
            out["axis"] = [float(x) for x in conn.axis]
        return out

    def compile(self, conn, cx, label):
        pa, pb = self._points(conn, cx, label)
        return pa, pb, cx.unit(conn.axis, f"{label} axis")

    def spatial_rows(self, entry):
        return 6

    def arrays(self, entries):
        n = len(entries)
        return ({"pin_a": _ints([e[0] for e in entries]), "pin_b": _ints([e[1] for e in entries])},
                {"pin_axis": _floats([e[2] for e in entries], (n, 3))})

    def planar_ok(self, model, p, z):
        if p.pin_axis.size and np.any(np.abs(p.pin_axis[..., :2]) > 1e-9):
            return False
        return not (len(model.pin_a) and np.any(np.abs(z[:, model.pin_a] - z[:, model.pin_b]) > 1e-7))

    # rows: 2 per pin (x, y); cols (x_a|y_a, alpha_a, x_b|y_b, alpha_b)
    def planar_block(self, m, labels):
        kc, n = m.point_comp, len(m.pin_a)
        ca, cb = kc[m.pin_a], kc[m.pin_b]
        rows, cols = [], []
        for d in range(2):
            r = 2 * np.arange(n) + d
            rows += [r, r, r, r]
            cols += [3 * ca + d, 3 * ca + 2, 3 * cb + d, 3 * cb + 2]
        return Block(_cat(rows), _cat(cols), _rep(labels, 2))

    def planar_eval(self, ev, blk):
        m = ev.model
        Pa, wa = ev.world(m.pin_a)
        Pb, wb = ev.world(m.pin_b)
        C = (Pa - Pb).reshape(ev.B, -1)
        if not ev.jac:
            return C, []
        one = np.ones((ev.B, len(m.pin_a)))
        # perp(w) = (-wy, wx): d = 0 uses -wy, d = 1 uses wx
        return C, [one, -wa[..., 1], -one, wb[..., 1], one, wa[..., 0], -one, -wb[..., 0]]

    def spatial_block(self, m, labels):
        kc, n = m.point_comp, len(m.pin_a)
        ca, cb = kc[m.pin_a], kc[m.pin_b]
        base = 6 * np.arange(n)
        rows, cols = [], []
        for d in range(3):
            rows += [base + d] * 8
            cols += [6 * ca + d, 6 * ca + 3, 6 * ca + 4, 6 * ca + 5, 6 * cb + d, 6 * cb + 3, 6 * cb + 4, 6 * cb + 5]
        for d in range(3):
            rows += [base + 3 + d] * 6
            cols += [6 * ca + 3, 6 * ca + 4, 6 * ca + 5, 6 * cb + 3, 6 * cb + 4, 6 * cb + 5]
        return Block(_cat(rows), _cat(cols), _rep(labels, 6))

    def spatial_eval(self, ev, blk):
        m, B = ev.model, ev.B
        Pa, dwa, ka = ev.point(m.pin_a)
        Pb, dwb, kb = ev.point(m.pin_b)
        va, dva = ev.vec(ev.p.pin_axis, ka)
        vb, dvb = ev.vec(ev.p.pin_axis, kb)
        C = np.concatenate([Pa - Pb, va - vb], -1).reshape(B, -1)  # (B, 6 npin)
        if not ev.jac:
            return C, []
        one = np.ones((B, len(m.pin_a)))
        vals = []
        for d in range(3):
            vals += [one, dwa[..., 0, d], dwa[..., 1, d], dwa[..., 2, d],
                     -one, -dwb[..., 0, d], -dwb[..., 1, d], -dwb[..., 2, d]]
        for d in range(3):
            vals += [dva[..., 0, d], dva[..., 1, d], dva[..., 2, d], -dvb[..., 0, d], -dvb[..., 1, d], -dvb[..., 2, d]]
        return C, vals


class PointOnLineKind(_TwoPoints):
    """Point a on the line through b along ``direction`` (3 rows; +3 axis rows with a lock)."""

    name, cls = "point_on_line", PointOnLine
    keys = frozenset({"type", "a", "b", "direction", "lock_rotation", "axis"})
    model_fields, param_fields = ("pol_a", "pol_b", "pol_lock"), ("pol_dir", "pol_axis")

    def rename(self, conn, point, comp):
        return PointOnLine(point(conn.a), point(conn.b), conn.direction.copy(), conn.lock_rotation, conn.axis.copy())

    def read(self, r, c, w, point_ref, comp_ref):
        return PointOnLine(point_ref(c, "a", f"{w}.a"), point_ref(c, "b", f"{w}.b"),
                           direction=r.vector(c, "direction", f"{w}.direction", nonzero=True),
                           lock_rotation=r.boolean(c, "lock_rotation", f"{w}.lock_rotation", False),
                           axis=r.vector(c, "axis", f"{w}.axis", default=[0, 0, 1], nonzero=True))

    def write(self, conn, k):
        out = {"type": "point_on_line", "a": str(conn.a), "b": str(conn.b),
               "direction": [float(x) for x in conn.direction], "lock_rotation": bool(conn.lock_rotation)}
        if not _is_z(conn.axis):
            out["axis"] = [float(x) for x in conn.axis]
        return out

    def compile(self, conn, cx, label):
        pa, pb = self._points(conn, cx, label)
        return (pa, pb, cx.unit(conn.direction, f"{label} direction"), bool(conn.lock_rotation),
                cx.unit(conn.axis, f"{label} axis"))

    def spatial_rows(self, entry):
        return 6 if entry[3] else 3

    def arrays(self, entries):
        n = len(entries)
        return ({"pol_a": _ints([e[0] for e in entries]), "pol_b": _ints([e[1] for e in entries]),
                 "pol_lock": np.array([e[3] for e in entries], dtype=bool)},
                {"pol_dir": _floats([e[2] for e in entries], (n, 3)),
                 "pol_axis": _floats([e[4] for e in entries], (n, 3))})

    def planar_ok(self, model, p, z):
        if p.pol_dir.size and np.any(np.abs(p.pol_dir[..., 2]) > 1e-9):
            return False
        if p.pol_axis.size and np.any(np.abs(p.pol_axis[..., :2]) > 1e-9):
            return False
        return not (len(model.pol_a) and np.any(np.abs(z[:, model.pol_a] - z[:, model.pol_b]) > 1e-7))

    # one row (the in-plane normal offset); cols x_a, y_a, alpha_a, x_b, y_b, alpha_b
    def planar_block(self, m, labels):
        kc = m.point_comp
        r = np.arange(len(m.pol_a))
        pa, pb = kc[m.pol_a], kc[m.pol_b]
        cols = [3 * pa, 3 * pa + 1, 3 * pa + 2, 3 * pb, 3 * pb + 1, 3 * pb + 2]
        return Block(_cat([r] * 6), _cat(cols), list(labels))

    def planar_eval(self, ev, blk):
        m, S, p = ev.model, ev.S, ev.p
        Pa, wa = ev.world(m.pol_a)
        Pb, wb = ev.world(m.pol_b)
        ab = S[:, m.point_comp[m.pol_b], 2]
        c, s = np.cos(ab), np.sin(ab)
        dx, dy = p.pol_dir[..., 0], p.pol_dir[..., 1]
        Dx, Dy = c * dx - s * dy, s * dx + c * dy
        q = Pa - Pb
        C = Dx * q[..., 1] - Dy * q[..., 0]
        if not ev.jac:
            return C, []
        nx, ny = -Dy, Dx
        npa = nx * -wa[..., 1] + ny * wa[..., 0]
        npb = nx * -wb[..., 1] + ny * wb[..., 0]
        dq = -(Dx * q[..., 0] + Dy * q[..., 1])
        return C, [nx, ny, npa, -nx, -ny, dq - npb]

    def spatial_block(self, m, labels):
        kc, n = m.point_comp, len(m.pol_a)
        pa, pb = kc[m.pol_a], kc[m.pol_b]
        rows, cols = [], []
        base = 3 * np.arange(n)
        for d in range(3):
            rows += [base + d] * 12
            cols += [6 * pa + e for e in range(6)] + [6 * pb + e for e in range(6)]
        li = np.flatnonzero(m.pol_lock)
        la, lb = kc[m.pol_a[li]], kc[m.pol_b[li]]
        base = 3 * n + 3 * np.arange(len(li))
        for d in range(3):
            rows += [base + d] * 6
            cols += [6 * la + 3, 6 * la + 4, 6 * la + 5, 6 * lb + 3, 6 * lb + 4, 6 * lb + 5]
        return Block(_cat(rows), _cat(cols), _rep(labels, 3) + _rep([labels[i] for i in li], 3), {"lock": li})

    def spatial_eval(self, ev, blk):
        m, B, p = ev.model, ev.B, ev.p
        n = len(m.pol_a)
        Pa, dwa, ka = ev.point(m.pol_a)
        Pb, dwb, kb = ev.point(m.pol_b)
        D, dD = ev.vec(p.pol_dir, kb)
        q = Pa - Pb
        parts = [np.cross(D, q).reshape(B, -1)]
        vals = []
        if ev.jac:
            # d(D x q) = dD x q + D x dq; dq/ds_a: T -> I, angle j -> dwa[j]; dq/ds_b: -I, -dwb[j]
            eye = np.broadcast_to(np.eye(3), (B, n, 3, 3))
            Da = np.cross(D[:, :, None, :], np.concatenate([eye, dwa], 2))  # (B, npol, 6, 3)
            Db = np.cross(D[:, :, None, :], -np.concatenate([eye, dwb], 2))
            Db[:, :, 3:] += np.cross(dD, q[:, :, None, :])
            for d in range(3):
                vals += [Da[..., e, d] for e in range(6)] + [Db[..., e, d] for e in range(6)]
        li = blk.data["lock"]
        if len(li):
            ka, kb = ka[li], kb[li]
            ax = p.pol_axis[:, li]
            va, dva = ev.vec(ax, ka)
            vb, dvb = ev.vec(ax, kb)
            parts.append((va - vb).reshape(B, -1))
            if ev.jac:
                for d in range(3):
                    vals += [dva[..., 0, d], dva[..., 1, d], dva[..., 2, d],
                             -dvb[..., 0, d], -dvb[..., 1, d], -dvb[..., 2, d]]
        return np.concatenate(parts, 1), vals


# ----- one-row and fixed-state kinds: the same rows in both forms, on the phase column ---------------
def gear_phase(model, alpha_b: np.ndarray, ratio: np.ndarray):
    """f(alpha_b) and df/dalpha_b, (B, nph) each, of every phase connection at phases of
    their b sides alpha_b (B, nph) rad: ratio * alpha_b, or the connection's profile."""
    f = alpha_b * ratio
    df = np.broadcast_to(ratio, alpha_b.shape).copy()
    for k, prof in enumerate(model.ph_profile):
        if prof is not None:
            v, d = prof(alpha_b[:, k])
            f[:, k], df[:, k] = np.asarray(v, float), np.asarray(d, float)
    return f, df


def profile_samples(profile):
    """(input, output) sample arrays (revolutions) a Phase profile was built from, or None.

    A profile is written to a file as its samples: ``PhaseProfile.radians`` (bound method)
    or any callable with a ``samples`` attribute qualifies.
    """
    for obj in (profile, getattr(profile, "__self__", None)):
        s = getattr(obj, "samples", None)
        if s is not None:
            return np.asarray(s[0], float), np.asarray(s[1], float)
    return None


def profile_from_samples(alpha_in, alpha_out):
    """The Phase.profile callable (rad -> (f, df)) of a timing profile given by its samples (rev)."""
    from mechhw.design.gears.noncircular import PhaseProfile

    return PhaseProfile(alpha_in, alpha_out).radians


class _OneRow(Kind):
    """Kinds whose rows are on the phase column of each component (``ev.alpha``), both forms."""

    def planar_block(self, m, labels):
        return self.block(m, labels, 3)

    def spatial_block(self, m, labels):
        return self.block(m, labels, 6)

    def spatial_eval(self, ev, blk):  # the same rows on the phase column
        return self.planar_eval(ev, blk)


class PhaseKind(_OneRow):
    """Gear contact ``alpha_a = offset + ratio alpha_b`` or ``offset + profile(alpha_b)`` (1 row)."""

    name, cls = "phase", Phase
    keys = frozenset({"type", "a", "b", "ratio", "offset", "profile"})
    model_fields, param_fields = ("ph_a", "ph_b", "ph_profile"), ("ph_ratio", "ph_offset")

    def components(self, conn):
        return (conn.a, conn.b)

    def rename(self, conn, point, comp):
        return Phase(comp(conn.a), comp(conn.b), conn.ratio, conn.offset, conn.profile)

    def rephase(self, conn, dalpha, shift):
        return dataclasses.replace(conn, offset=conn.offset + dalpha[conn.a] - conn.ratio * dalpha[conn.b])

    def read(self, r, c, w, point_ref, comp_ref):
        profile = None
        if "profile" in c:
            t = r.table(c, "profile", f"{w}.profile")
            r.keys(t, {"input", "output"}, f"{w}.profile")
            u, v = (r.numbers(t, key, f"{w}.profile.{key}") for key in ("input", "output"))
            if len(u) != len(v):
                r.fail(f"{w}.profile.output", f"must have as many numbers as input ({len(u)}), got {len(v)}")
            try:
                profile = profile_from_samples(u, v)
            except ValueError as e:
                r.fail(f"{w}.profile", getattr(e, "message", str(e)))
        conn = Phase(comp_ref(c, "a", f"{w}.a"), comp_ref(c, "b", f"{w}.b"),
                     ratio=r.number(c, "ratio", f"{w}.ratio", 1.0 if profile is not None else None),
                     offset=math.radians(r.number(c, "offset", f"{w}.offset", 0.0)), profile=profile)
        if conn.ratio == 0:
            r.fail(f"{w}.ratio", "must not be 0")
        return conn

    def write(self, conn, k):
        out = {"type": "phase", "a": conn.a, "b": conn.b, "ratio": float(conn.ratio)}
        if conn.offset:
            out["offset"] = math.degrees(float(conn.offset))
        if conn.profile is not None:
            s = profile_samples(conn.profile)
            if s is None:
                raise ValueError(f"connection {k}: this Phase profile cannot be written to an assembly file: "
                                 "it is a plain callable; build it from samples (PhaseProfile) instead")
            out["profile"] = {"input": [float(x) for x in s[0]], "output": [float(x) for x in s[1]]}
        return out

    def compile(self, conn, cx, label):
        a, b = cx.cref(conn.a, label), cx.cref(conn.b, label)
        if a == b:
            cx.fail(f"{label}: connects component '{conn.a}' to itself")
        return a, b, float(conn.ratio), float(conn.offset), conn.profile

    def spatial_rows(self, entry):
        return 1

    def arrays(self, entries):
        n = len(entries)
        return ({"ph_a": _ints([e[0] for e in entries]), "ph_b": _ints([e[1] for e in entries]),
                 "ph_profile": [e[4] for e in entries]},
                {"ph_ratio": _floats([e[2] for e in entries], (n,)), "ph_offset": _floats([e[3] for e in entries], (n,))})

    def block(self, m, labels, dof):
        r = np.arange(len(m.ph_a))
        return Block(_cat([r, r]), _cat([dof * m.ph_a + dof - 1, dof * m.ph_b + dof - 1]), list(labels))

    def planar_eval(self, ev, blk):
        m, S, p, al = ev.model, ev.S, ev.p, ev.alpha
        f, df = gear_phase(m, S[:, m.ph_b, al], p.ph_ratio)
        C = S[:, m.ph_a, al] - p.ph_offset - f
        return C, ([np.ones((ev.B, len(m.ph_a))), -df] if ev.jac else [])

class FixedKind(_OneRow):
    """Fixed state ``s = s_d``: 6 rows, or 5 with the phase free (a shaft); planar 3 or 2."""

    name, cls = "fixed", Fixed
    keys = frozenset({"type", "component", "free_phase"})
    model_fields, param_fields = ("fx_comp", "fx_free_phase"), ("fx_state",)

    def components(self, conn):
        return (conn.component,)

    def rename(self, conn, point, comp):
        return Fixed(comp(conn.component), conn.free_phase, None if conn.state is None else conn.state.copy())

    def read(self, r, c, w, point_ref, comp_ref):
        return Fixed(comp_ref(c, "component", f"{w}.component"),
                     free_phase=r.boolean(c, "free_phase", f"{w}.free_phase", False))

    def write(self, conn, k):
        if conn.state is not None:
            raise ValueError(f"connection {k}: Fixed with an explicit state cannot be written; "
                             f"set component {conn.component!r}'s pose instead")
        return {"type": "fixed", "component": conn.component, "free_phase": bool(conn.free_phase)}

    def compile(self, conn, cx, label):
        i = cx.cref(conn.component, label)
        comp = cx.asm.components[i]
        s = conn.state if conn.state is not None else np.concatenate([comp.position, comp.euler])
        return i, bool(conn.free_phase), s

    def spatial_rows(self, entry):
        return 5 if entry[1] else 6

    def arrays(self, entries):
        n = len(entries)
        return ({"fx_comp": _ints([e[0] for e in entries]), "fx_free_phase": np.array([e[1] for e in entries], bool)},
                {"fx_state": _floats([e[2] for e in entries], (n, 6))})

    def planar_ok(self, model, p, z):
        return not (p.fx_state.size and np.any(np.abs(np.sin(p.fx_state[..., 3:5])) > 1e-9))

    def block(self, m, labels, dof):
        if dof == 3:
            dims = [np.array([0, 1] if free else [0, 1, 2]) for free in m.fx_free_phase]
            src = [6 * i + (5 if d == 2 else d) for i, ds in enumerate(dims) for d in ds]
        else:
            dims = [np.arange(5) if free else np.arange(6) for free in m.fx_free_phase]
            src = [6 * i + d for i, ds in enumerate(dims) for d in ds]
        cols = _ints([dof * m.fx_comp[i] + d for i, ds in enumerate(dims) for d in ds])
        out = [lab for lab, ds in zip(labels, dims) for _ in ds]
        return Block(np.arange(len(cols)), cols, out, {"cols": cols, "src": _ints(src)})

    def planar_eval(self, ev, blk):
        B = ev.B
        C = ev.S.reshape(B, -1)[:, blk.data["cols"]] - ev.p.fx_state.reshape(B, -1)[:, blk.data["src"]]
        return C, ([np.ones((B, len(blk.data["cols"])))] if ev.jac else [])

class DriverKind(_OneRow):
    """The input driver ``alpha = offset + ratio 2 pi t`` (1 row; dC/dtheta = -1)."""

    name, cls = "driver", Driver
    keys = frozenset({"type", "component", "ratio", "offset"})
    model_fields, param_fields = ("drv_comp",), ("drv_ratio", "drv_offset")

    def components(self, conn):
        return (conn.component,)

    def rename(self, conn, point, comp):
        return Driver(comp(conn.component), conn.ratio, conn.offset)

    def rephase(self, conn, dalpha, shift):
        return dataclasses.replace(conn, offset=conn.offset + dalpha[conn.component] + conn.ratio * 2.0 * np.pi * shift)

    def read(self, r, c, w, point_ref, comp_ref):
        conn = Driver(comp_ref(c, "component", f"{w}.component"), ratio=r.number(c, "ratio", f"{w}.ratio", 1.0),
                      offset=math.radians(r.number(c, "offset", f"{w}.offset", 0.0)))
        if conn.ratio == 0:
            r.fail(f"{w}.ratio", "must not be 0")
        return conn

    def write(self, conn, k):
        return {"type": "driver", "component": conn.component, "ratio": float(conn.ratio),
                "offset": math.degrees(float(conn.offset))}

    def compile(self, conn, cx, label):
        return cx.cref(conn.component, label), float(conn.ratio), float(conn.offset)

    def spatial_rows(self, entry):
        return 1

    def arrays(self, entries):
        n = len(entries)
        return ({"drv_comp": _ints([e[0] for e in entries])},
                {"drv_ratio": _floats([e[1] for e in entries], (n,)), "drv_offset": _floats([e[2] for e in entries], (n,))})

    def block(self, m, labels, dof):
        return Block(np.arange(len(m.drv_comp)), _ints(dof * m.drv_comp + dof - 1), list(labels))

    def planar_eval(self, ev, blk):
        m = ev.model
        C = ev.S[:, m.drv_comp, ev.alpha] - ev.theta
        return C, ([np.ones((ev.B, len(m.drv_comp)))] if ev.jac else [])

PIN, POINT_ON_LINE, PHASE, FIXED, DRIVER = PinKind(), PointOnLineKind(), PhaseKind(), FixedKind(), DriverKind()
KINDS: dict[str, Kind] = {k.name: k for k in (PIN, POINT_ON_LINE, PHASE, FIXED, DRIVER)}  # row order
_BY_CLASS = {k.cls: k for k in KINDS.values()}


def kind_of(conn) -> Kind:
    """The table entry of a connection object."""
    try:
        return _BY_CLASS[type(conn)]
    except KeyError:
        raise TypeError(f"unknown connection kind {type(conn).__name__}") from None


def connection_label(conn, k: int) -> str:
    """A short human name for messages: ``pin#2 crank.B-coupler.B``."""
    return kind_of(conn).label(conn, k)
