"""Constraint residuals C(s) and analytic Jacobians dC/ds, vectorized over a batch.

Two exact forms of the same constraints (paper Sec. 3.1):

* ``Spatial``: state (T, gamma, beta, alpha) per component, R = Rx(gamma) Ry(beta) Rz(alpha),
  every row of every connection (pins 6, point-on-line 3 (+3), phase 1, fixed 6/5, driver 1).
* ``Planar``: state (x, y, alpha) per component, for models where ``Model.planar`` holds.
  The rows dropped here (pin z and axis rows, point-on-line in-plane rows, locks) are
  identically zero for any planar motion, so both forms have the same solutions.

Each connection kind's rows come from its entry in ``kinds.KINDS``; a form lays the kinds'
blocks out in table order. Jacobians come as a fixed sparsity pattern (rows, cols) plus
values (B, nnz), so one code path fills a dense batch (small systems) or a sparse matrix
(large single systems).
"""

from __future__ import annotations

import numpy as np

from mechhw.design.kinds import DRIVER, KINDS
from mechhw.design.model import Model, Params


class _Eval:
    """What a kind's rows need at one evaluation: states, parameters, driver angles, points."""

    def __init__(self, model: Model, p: Params, S: np.ndarray, theta: np.ndarray, jac: bool, alpha: int):
        self.model, self.p, self.S, self.theta, self.jac, self.alpha = model, p, S, theta, jac, alpha
        self.B = S.shape[0]


class _Form:
    """Rows of every connection kind in table order (``kinds.KINDS``), one block each."""

    dof: int

    def _layout(self, model: Model):
        self.model = model
        labels = model.conn_labels
        self.blocks, rows, cols, row_conn = [], [], [], []
        r0 = 0
        for name, kind in KINDS.items():
            n = kind.count(model)
            if not n:
                continue
            blk = self.block(kind, model, labels.get(name) or [f"{name}#{i}" for i in range(n)])
            self.blocks.append((kind, blk, r0))
            rows.append(blk.rows + r0)
            cols.append(blk.cols)
            row_conn += blk.labels
            r0 += blk.m
        self.m = r0
        self.n = self.dof * model.n_comp
        self.rows = np.concatenate(rows) if rows else np.zeros(0, int)
        self.cols = np.concatenate(cols) if cols else np.zeros(0, int)
        self.row_conn = row_conn
        self.r_drv = next(r for kind, _, r in self.blocks if kind is DRIVER)

    def _rows(self, ev, evaluate):
        """Residual (B, m) and Jacobian values (B, nnz) (None without ``ev.jac``) of every block."""
        C, vals = [], []
        for kind, blk, _ in self.blocks:
            c, v = evaluate(kind, ev, blk)
            C.append(c)
            vals += v
        C = np.concatenate(C, axis=1) if C else np.zeros((ev.B, 0))
        return C, (np.concatenate(vals, axis=1) if ev.jac else None)

    def theta_rows(self) -> np.ndarray:
        """Rows of the driver constraints (dC/dtheta = -1 there)."""
        return self.r_drv + np.arange(len(self.model.drv_comp))


def _mid(a: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Per-member parameters (B, k) broadcast against states (B, ..., N, d) -> (B, 1.., k)."""
    extra = S.ndim - 3
    return a.reshape(a.shape[:1] + (1,) * extra + a.shape[1:]) if extra > 0 else a


class Planar(_Form):
    """Planar constraints: state (B, N, 3) = (x, y, alpha); n = 3N unknowns."""

    dof = 3

    def __init__(self, model: Model):
        self._layout(model)

    @staticmethod
    def block(kind, model, labels):
        return kind.planar_block(model, labels)

    # --- state conversion ---------------------------------------------------------------
    @staticmethod
    def from_spatial(S6: np.ndarray) -> np.ndarray:
        return S6[..., [0, 1, 5]]

    @staticmethod
    def to_spatial(S3: np.ndarray, template6: np.ndarray) -> np.ndarray:
        """Planar states (..., N, 3) -> spatial (..., N, 6); z, gamma, beta from the template."""
        out = np.empty(S3.shape[:-1] + (6,))
        out[..., 0], out[..., 1], out[..., 5] = S3[..., 0], S3[..., 1], S3[..., 2]
        out[..., 2:5] = template6[..., 2:5]
        return out

    def world_points(self, p: Params, S: np.ndarray, idx: np.ndarray):
        """World xy of points ``idx`` and their lever arms. S (B, ..., N, 3) -> (B, ..., k, 2) each."""
        k = self.model.point_comp[idx]
        a = S[..., k, 2]
        c, s = np.cos(a), np.sin(a)
        lx, ly = _mid(p.points[:, idx, 0], S), _mid(p.points[:, idx, 1], S)
        wx, wy = c * lx - s * ly, s * lx + c * ly
        return np.stack([S[..., k, 0] + wx, S[..., k, 1] + wy], -1), np.stack([wx, wy], -1)

    def evaluate(self, p: Params, S: np.ndarray, theta: np.ndarray, jac: bool = True):
        """Residual (B, m) and Jacobian values (B, nnz) at states S (B, N, 3).

        theta (B, ndrv): driver angles (rad).
        """
        ev = _Eval(self.model, p, S, theta, jac, alpha=2)
        ev.world = lambda idx: self.world_points(p, S, idx)
        return self._rows(ev, lambda kind, e, blk: kind.planar_eval(e, blk))


class Spatial(_Form):
    """Full 3-D constraints: state (B, N, 6) = (T, gamma, beta, alpha); n = 6N unknowns."""

    dof = 6

    def __init__(self, model: Model):
        self._layout(model)

    @staticmethod
    def block(kind, model, labels):
        return kind.spatial_block(model, labels)

    @staticmethod
    def rotations(S: np.ndarray, base: np.ndarray | None = None):
        """R (B, N, 3, 3) and dR/d(gamma, beta, alpha) (B, N, 3, 3, 3) (derivative index first).

        R = base Rx(gamma) Ry(beta) Rz(alpha); ``base`` (B, N, 3, 3) is the chart that keeps
        the Euler angles away from gimbal lock (see ``rechart``); None = identity.
        """
        g, b, a = S[..., 3], S[..., 4], S[..., 5]
        z, o = np.zeros_like(g), np.ones_like(g)
        cg, sg, cb, sb, ca, sa = np.cos(g), np.sin(g), np.cos(b), np.sin(b), np.cos(a), np.sin(a)
        def mat(*e):
            return np.stack(e, -1).reshape(g.shape + (3, 3))
        Rx = mat(o, z, z, z, cg, -sg, z, sg, cg)
        Ry = mat(cb, z, sb, z, o, z, -sb, z, cb)
        Rz = mat(ca, -sa, z, sa, ca, z, z, z, o)
        dRx = mat(z, z, z, z, -sg, -cg, z, cg, -sg)
        dRy = mat(-sb, z, cb, z, z, z, -cb, z, -sb)
        dRz = mat(-sa, -ca, z, ca, -sa, z, z, z, z)
        RyRz = Ry @ Rz
        R = Rx @ RyRz
        dR = np.stack([dRx @ RyRz, Rx @ (dRy @ Rz), Rx @ (Ry @ dRz)], axis=-3)
        if base is not None:
            R = base @ R
            dR = base[..., None, :, :] @ dR
        return R, dR

    def evaluate(self, p: Params, S: np.ndarray, theta: np.ndarray, jac: bool = True, base=None):
        """Residual (B, m) and Jacobian values (B, nnz) at charted states S (B, N, 6).

        theta (B, ndrv): driver angles (rad); base (B, N, 3, 3): the charts (None = identity).
        """
        R, dR = self.rotations(S, base)
        kc = self.model.point_comp
        T = S[..., :3]
        ev = _Eval(self.model, p, S, theta, jac, alpha=5)

        def point(idx):
            """World points (B, k, 3), their derivatives by the 3 angles (B, k, 3, 3), components."""
            k = kc[idx]
            x = p.points[:, idx]  # (B, k, 3)
            w = np.einsum("bkij,bkj->bki", R[:, k], x)
            dw = np.einsum("bkdij,bkj->bkdi", dR[:, k], x)  # (B, k, 3 angles, 3)
            return T[:, k] + w, dw, k

        def vec(v, k):
            """Local vectors v (B, k, 3) on components k in world axes, and their angle derivatives."""
            return np.einsum("bkij,bkj->bki", R[:, k], v), np.einsum("bkdij,bkj->bkdi", dR[:, k], v)

        ev.point, ev.vec = point, vec
        return self._rows(ev, lambda kind, e, blk: kind.spatial_eval(e, blk))


def euler_of(R: np.ndarray) -> np.ndarray:
    """Plain Euler angles (..., 3) (gamma, beta, alpha) of R = Rx Ry Rz (..., 3, 3)."""
    sb = np.clip(R[..., 0, 2], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.sqrt(np.maximum(0.0, 1.0 - sb * sb))
    regular = cb > 1e-9
    g = np.where(regular, np.arctan2(-R[..., 1, 2], R[..., 2, 2]), 0.0)
    a = np.where(regular, np.arctan2(-R[..., 0, 1], R[..., 0, 0]), np.arctan2(R[..., 1, 0], R[..., 1, 1]))
    return np.stack([g, b, a], -1)


def rechart(S: np.ndarray, base: np.ndarray, movable: np.ndarray):
    """Fold the tilt of movable components into their chart: base <- base Rx(g) Ry(b), g = b = 0.

    The paper re-decomposes the orientation near a singularity; folding at every accepted
    step is the same idea taken all the way: in its own chart a component sits at
    gamma = beta = 0, where the three rotation axes are orthonormal, so the Jacobian never
    degenerates. alpha, the phase about the local z axis, is unchanged, so phase and
    driver constraints keep their meaning. Components with fixed-state rows (fixed bodies,
    shafts) keep the identity chart: those rows compare plain Euler angles (their tilt is
    held by the rows, so their Jacobian stays regular). S (B, N, 6), base (B, N, 3, 3).
    """
    tilt = S.copy()
    tilt[..., 5] = 0.0
    Q, _ = Spatial.rotations(tilt, base)
    S = S.copy()
    base = np.where(movable[None, :, None, None], Q, base)
    S[..., 3:5] = np.where(movable[None, :, None], 0.0, S[..., 3:5])
    return S, base


def plain_states(S: np.ndarray, base: np.ndarray | None) -> np.ndarray:
    """Charted states -> plain Euler states (..., N, 6) with R = Rx Ry Rz (alpha kept near S's)."""
    if base is None:
        return S
    R, _ = Spatial.rotations(S, base)
    out = S.copy()
    e = euler_of(R)
    # keep alpha continuous with the charted phase where the chart has no twist
    e[..., 2] = S[..., 5] + np.angle(np.exp(1j * (e[..., 2] - S[..., 5])))
    out[..., 3:] = e
    return out


def dense(form, vals: np.ndarray) -> np.ndarray:
    """Scatter Jacobian values (B, nnz) into a dense (B, m, n) array.

    Every (row, col) of the pattern is distinct (a connection never joins a component
    to itself), so plain assignment is exact.
    """
    B = vals.shape[0]
    J = np.zeros((B, form.m * form.n))
    J[:, form.rows * form.n + form.cols] = vals
    return J.reshape(B, form.m, form.n)
