"""The similarity transform ``x -> scale R x + t`` and the placement of an assembly by one.

One type for every place a curve or a mechanism is moved onto another: curve alignment
(:func:`align`), database matches (``database.Match``) and the placement variables
of synthesis. Lengths mm, angles rad.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from mechhw.design.assembly import Assembly, Component
from mechhw.design.constraints import euler_of
from mechhw.design.curves import DegenerateCurve, resample
from mechhw.design.kinds import kind_of
from mechhw.design.model import euler_matrix


@dataclasses.dataclass
class Similarity:
    """x -> scale R x + t. R (d, d) proper rotation, t (d,) mm; d = 2 or 3."""

    scale: float
    R: np.ndarray
    t: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.t)

    @property
    def angle(self) -> float:
        """Rotation angle (rad) about z of a 2-D similarity (of R's xy block in 3-D)."""
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Points (..., >= d) -> placed points (..., d); extra coordinates are dropped."""
        return self.scale * np.asarray(x)[..., : self.dim] @ self.R.T + self.t

    def as_3d(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(scale, R (3, 3), t (3,)): a 2-D placement is a rotation about z in the z = 0 plane."""
        if self.dim == 3:
            return self.scale, self.R, self.t
        R = np.eye(3)
        R[:2, :2] = self.R
        return self.scale, R, np.append(self.t, 0.0)

    @staticmethod
    def identity(dim: int) -> "Similarity":
        return Similarity(1.0, np.eye(dim), np.zeros(dim))

    @staticmethod
    def planar(scale: float, angle: float, t) -> "Similarity":
        """A 2-D similarity from its scale, rotation angle (rad) and translation (2,)."""
        c, s = np.cos(angle), np.sin(angle)
        return Similarity(float(scale), np.array([[c, -s], [s, c]]), np.asarray(t, float).copy())

    def to_vector(self) -> np.ndarray:
        """(log scale, angle, tx, ty) in 2-D; (log scale, rotation vector (3,), t (3,)) in 3-D."""
        if self.dim == 2:
            return np.array([np.log(self.scale), self.angle, *self.t])
        return np.concatenate([[np.log(self.scale)], Rotation.from_matrix(self.R).as_rotvec(), self.t])

    @staticmethod
    def from_vector(v: np.ndarray, dim: int) -> "Similarity":
        """Inverse of :meth:`to_vector`."""
        v = np.asarray(v, float)
        if dim == 2:
            return Similarity.planar(np.exp(v[0]), v[1], v[2:4])
        return Similarity(float(np.exp(v[0])), Rotation.from_rotvec(v[1:4]).as_matrix(), v[4:7].copy())


def rotation_derivatives(v: np.ndarray, dim: int) -> np.ndarray:
    """dR/d(angle variables) of ``Similarity.from_vector(v)``: (1, 2, 2) in 2-D (closed form),
    (3, 3, 3) in 3-D (central differences of the rotation matrix only: exact to ~1e-10)."""
    if dim == 2:
        c, s = np.cos(v[1]), np.sin(v[1])
        return np.array([[[-s, -c], [c, -s]]])
    h = 1e-6
    out = np.empty((3, 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        out[k] = (Rotation.from_rotvec(v[1:4] + e).as_matrix() - Rotation.from_rotvec(v[1:4] - e).as_matrix()) / (2 * h)
    return out


def place_assembly(asm: Assembly, sim: Similarity, phase_shift: float = 0.0) -> Assembly:
    """A copy of ``asm`` moved by the similarity ``sim`` (and driven ``phase_shift`` rev ahead).

    Every component's pose becomes ``R_sim R_c`` at ``scale R_sim position + t``; local
    points, centres of mass scale by ``scale`` (masses by scale, inertias by scale^3: bars).
    Local axes and line directions are unchanged (they turn with their components). Driver
    and Phase offsets absorb the change of each component's phase angle, so the placed
    assembly's marker at phase t is ``sim.apply(x(t + phase_shift))`` of the original.
    """
    s, R, t = sim.as_3d()
    comps, dalpha = [], {}
    for c in asm.components:
        g, b, a = (float(x) for x in euler_of(R @ euler_matrix(*c.euler)))
        # the phase alpha' of the placed component differs from alpha by a constant, since
        # R R0 Rz(alpha) = Rx(g) Ry(b) Rz(a0' + alpha - a0) for the same g, b
        dalpha[c.name] = a - c.euler[2]
        comps.append(Component(
            c.name, points={k: s * v for k, v in c.points.items()}, position=s * (R @ c.position) + t,
            euler=np.array([g, b, a]), mass=c.mass * s, com=None if c.com is None else s * c.com,
            inertia=None if c.inertia is None else c.inertia * s**3, fixed=c.fixed))
    conns = [kind_of(conn).rephase(conn, dalpha, phase_shift) for conn in asm.connections]
    return Assembly(asm.name, comps, conns, [dataclasses.replace(m) for m in asm.markers], gravity=asm.gravity.copy())


# ----- curve alignment (Sec. 4: place a database mechanism onto the user's curve) ----------
class Alignment(NamedTuple):
    """The similarity mapping a source curve onto a target (x -> scale R x + t), and the fit."""

    similarity: Similarity  # 2-D, R det +1, t in target units
    offset: int  # resampled source point (k + offset) % N pairs with target point k
    aligned: np.ndarray  # (n, 2) the original source points, transformed
    rms: float  # root mean square of the N paired residuals, target unit


def align(source, target, n_samples: int | None = None) -> Alignment:
    """Best similarity (scale, rotation, translation; no reflection) from source onto target.

    source : (n, 2), target : (m, 2) closed curves. Both are resampled to N = n_samples
    (default max(n, m)) equal arc-length points; for every cyclic correspondence offset the
    optimal rotation and scale are closed form (Umeyama / complex Procrustes), and the
    complex cross-correlation z(l) = sum_k b_k conj(a_(k+l)) evaluates all offsets in one FFT:
    the best offset maximizes |z(l)|, R = rotation by arg z, scale = |z| / sum |a|^2.
    """
    src, tgt = np.asarray(source, float), np.asarray(target, float)
    if src.ndim != 2 or src.shape[1] != 2 or tgt.ndim != 2 or tgt.shape[1] != 2:
        raise ValueError(f"align needs (n, 2) curves, got {src.shape} and {tgt.shape}")
    N = int(n_samples or max(len(src), len(tgt)))
    a, b = resample(src, N), resample(tgt, N)
    ma, mb = a.mean(0), b.mean(0)  # a cyclic shift keeps the centroid: it is offset-free
    za = (a[:, 0] - ma[0]) + 1j * (a[:, 1] - ma[1])
    zb = (b[:, 0] - mb[0]) + 1j * (b[:, 1] - mb[1])
    z = np.fft.ifft(np.fft.fft(za) * np.conj(np.fft.fft(zb)))  # sum_k a_(k+l) conj(b_k)
    z = np.conj(z)  # sum_k b_k conj(a_(k+l)): b ~ s e^(i phi) a
    offset = int(np.argmax(np.abs(z)))
    naa = float((np.abs(za) ** 2).sum())
    if naa == 0.0:
        raise DegenerateCurve([0], "source curve has no extent")
    zbest = z[offset]
    scale = float(np.abs(zbest) / naa)
    phi = float(np.angle(zbest))
    sim = Similarity.planar(scale, phi, np.zeros(2))
    sim.t = mb - scale * sim.R @ ma
    fitted = sim.apply(np.roll(a, -offset, axis=0))  # paired with b point by point
    rms = float(np.sqrt(((fitted - b) ** 2).sum(axis=1).mean()))
    return Alignment(sim, offset, sim.apply(src), rms)


def align_batch(sources, target, n_samples: int | None = None) -> list[Alignment]:
    """:func:`align` of several sources onto one target, in one pass of batched array calls.

    sources : (B, n, 2) closed curves sharing n; target : (m, 2). The same Procrustes over
    every cyclic offset as :func:`align` (N = n_samples, default max(n, m), points); the
    target is resampled once. Returns B Alignments, in the order of the sources.
    """
    src, tgt = np.asarray(sources, float), np.asarray(target, float)
    if src.ndim != 3 or src.shape[2] != 2 or tgt.ndim != 2 or tgt.shape[1] != 2:
        raise ValueError(f"align_batch needs (B, n, 2) sources and an (m, 2) target, got {src.shape} and {tgt.shape}")
    if not len(src):
        return []
    N = int(n_samples or max(src.shape[1], len(tgt)))
    a, b = resample(src, N), resample(tgt, N)  # (B, N, 2), (N, 2)
    ma, mb = a.mean(1), b.mean(0)
    za = (a[..., 0] - ma[:, None, 0]) + 1j * (a[..., 1] - ma[:, None, 1])  # (B, N)
    zb = (b[:, 0] - mb[0]) + 1j * (b[:, 1] - mb[1])
    z = np.conj(np.fft.ifft(np.fft.fft(za, axis=1) * np.conj(np.fft.fft(zb)), axis=1))  # (B, N)
    offset = np.argmax(np.abs(z), axis=1)
    naa = (np.abs(za) ** 2).sum(1)
    if not (naa > 0).all():
        raise DegenerateCurve(np.flatnonzero(~(naa > 0)), "source curve has no extent")
    zbest = z[np.arange(len(z)), offset]
    scale, phi = np.abs(zbest) / naa, np.angle(zbest)
    c, s = np.cos(phi), np.sin(phi)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], 1)  # (B, 2, 2)
    t = mb - scale[:, None] * np.einsum("bij,bj->bi", R, ma)
    rolled = a[np.arange(len(a))[:, None], (np.arange(N)[None] + offset[:, None]) % N]  # (B, N, 2)
    fitted = scale[:, None, None] * np.einsum("bnj,bij->bni", rolled, R) + t[:, None]
    rms = np.sqrt(((fitted - b) ** 2).sum(-1).mean(1))
    placed = scale[:, None, None] * np.einsum("bnj,bij->bni", src, R) + t[:, None]
    return [Alignment(Similarity(float(scale[i]), R[i], t[i].copy()), int(offset[i]), placed[i], float(rms[i]))
            for i in range(len(src))]
