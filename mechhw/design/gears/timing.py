"""Timing in synthesis (paper Sec. 4.3): an untimed mechanism plus the non-circular pair that times it.

A timed target gives each point j a phase phi_j (rev of the input). The untimed fit of Eq. 2
pairs each point with the mechanism phase t_j where the marker passes it. A non-circular
pair between a new input gear (phase u) and the mechanism's crank makes the mechanism run at
t = t_0 + d F(u - phi_0) with F(phi_j - phi_0) = d (t_j - t_0) (mod 1), d = +1 when the
mechanism passes the points in the timing's order and -1 when it runs against it. F is the
``PhaseProfile`` through those samples, so the marker reaches point j at input phase phi_j:
Eq. 2 with timing, met by the pair instead of by the linkage. Phases rev, lengths mm.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mechhw.design.assembly import Driver, Fixed, Phase
from mechhw.design.gears.flatten import crank_axis, pair_components
from mechhw.design.gears.noncircular import DEFAULT_MODULE, NoncircularPair, PhaseProfile
from mechhw.errors import GearError, ProfileError

DRIVER, OUTPUT = "timing_driver", "timing_output"
DISTANCES = (36.0, 48.0, 64.0, 96.0, 128.0)  # mm tried in turn until the pair prints (module 1.5)


@dataclasses.dataclass
class TimingPair:
    """The pair that times a mechanism: profile F, phi_0 and t_0 (rev), direction d = +-1."""

    profile: PhaseProfile
    phi0: float
    t0: float
    direction: int
    pair: NoncircularPair | None = None
    teeth: int = 0
    module: float = 0.0

    def mechanism_phase(self, phi):
        """Mechanism phase t (rev, unwrapped) at input phases phi (rev)."""
        return self.t0 + self.direction * self.profile(np.asarray(phi, float) - self.phi0)


def timing_profile(corr, phases) -> TimingPair:
    """The profile that sends input phase phi_j to mechanism phase t_j: corr (m,) and phases (m,) rev.

    ProfileError (field ``phase``) when the correspondences do not run one way round the
    cycle as the timestamps do, or two points share a phase.
    """
    corr, phases = np.asarray(corr, float), np.asarray(phases, float)
    order = np.argsort(phases % 1.0)
    a = (phases[order] - phases[order][0]) % 1.0
    t = corr[order]
    if np.any(np.diff(a) <= 0):
        raise ProfileError("target", "phase", "two target points have the same phase")
    for d in (1, -1):
        b = (d * (t - t[0])) % 1.0
        if np.all(np.diff(b) > 0):
            prof = PhaseProfile(a[1:], b[1:])
            return TimingPair(prof, float(phases[order][0] % 1.0), float(t[0]), d)
    raise ProfileError("target", "phase", "the fitted mechanism passes the points in another order than their "
                                          "phases: no gear pair gives this timing")


def is_monotone(corr, phases) -> bool:
    """Whether correspondences (m,) rev run one way round the cycle in the order of ``phases`` (m,)."""
    a = np.asarray(corr, float)[np.argsort(np.asarray(phases, float) % 1.0)]
    return any(np.all(np.diff((d * (a - a[0])) % 1.0) > 0) for d in (1, -1))


def _dp_offsets(D: np.ndarray):
    """Cyclic monotone assignment: D (m, N) squared distances of m ordered points to N curve
    samples; returns (cost, start k0, offsets s (m,) with 0 = s_0 < s_1 < ... < N)."""
    m, N = D.shape
    k0 = np.arange(N)[:, None]
    idx = (k0 + np.arange(N)[None]) % N  # (N starts, N offsets)

    V = np.full((N, N), np.inf)
    V[:, 0] = D[0]
    inf = np.full((N, 1), np.inf)
    for j in range(1, m):  # V[k0, s]: best cost of points 0..j with point j at offset s from start k0
        V = D[j][idx] + np.concatenate([inf, np.minimum.accumulate(V, axis=1)[:, :-1]], axis=1)
    kbest = int(np.argmin(V.min(axis=1)))
    cost = float(V[kbest].min())
    # again for the best start only, keeping the path
    row = np.full(N, np.inf)
    row[0] = D[0, kbest]
    rows = [row]
    for j in range(1, m):
        prev = np.minimum.accumulate(rows[-1])
        excl = np.concatenate([[np.inf], prev[:-1]])
        rows.append(D[j][(kbest + np.arange(N)) % N] + excl)
    s = np.empty(m, int)
    s[-1] = int(np.argmin(rows[-1]))
    for j in range(m - 2, -1, -1):
        s[j] = int(np.argmin(rows[j][: s[j + 1]]))
    return cost, kbest, s


def monotone_correspondence(curve, points, phases):
    """Phases (m,) rev on a closed curve sampled at k / N (curve (N, d) mm) for the target points
    (m, d) so that the points are passed in the order of their ``phases`` (either way round),
    minimising the summed squared distance (dynamic programming over every start, then a
    parabolic refinement of each phase between its neighbours)."""
    curve, points = np.asarray(curve, float), np.asarray(points, float)
    N = len(curve)
    order = np.argsort(np.asarray(phases, float) % 1.0)
    X = points[order]
    best = None
    for d in (1, -1):
        C = curve if d == 1 else curve[(-np.arange(N)) % N]
        D = ((C[None, :, :] - X[:, None, :]) ** 2).sum(-1)
        cost, k0, s = _dp_offsets(D)
        if best is None or cost < best[0]:
            best = (cost, d, k0, s, D)
    _, d, k0, s, D = best
    k = (k0 + s) % N
    f0, fm, fp = D[np.arange(len(k)), k], D[np.arange(len(k)), (k - 1) % N], D[np.arange(len(k)), (k + 1) % N]
    den = fm - 2 * f0 + fp
    delta = np.where(den > 0, 0.5 * (fm - fp) / np.where(den > 0, den, 1.0), 0.0)
    delta = np.clip(delta, -0.45, 0.45)  # stays strictly between the neighbours' samples
    t = (d * (k0 + s + delta) / N) % 1.0
    out = np.empty(len(points))
    out[order] = t
    return out


def fit_pair(tp: TimingPair, module: float = DEFAULT_MODULE, distances=DISTANCES) -> TimingPair:
    """The first centre distance of ``distances`` (mm) at which the pair of ``tp`` prints with
    teeth of ``module``; GearError naming the rule that fails at the largest one."""
    err = None
    for A in distances:
        pair = NoncircularPair(tp.profile, A)
        try:
            n, m = pair.fit_teeth(module=module)
        except ProfileError as e:
            err = e
            continue
        return dataclasses.replace(tp, pair=pair, teeth=n, module=m)
    raise GearError("timing pair", err.constraint, f"{err.where}: {err.message} (at {distances[-1]:g} mm)")


def timed_assembly(assembly, traj, tp: TimingPair):
    """``assembly`` (its one Driver on the mechanism's crank) driven through the timing pair:
    a new input gear ``timing_driver`` carries the Driver (input phase phi), ``timing_output`` sits
    on the crank's axis and follows F (the file form of a profile: an increasing map, though the
    printed pair turns its gears opposite ways), and the crank is keyed to it."""
    drv, axis = crank_axis(assembly, traj)
    z = float(min((c.position[2] + p[2] for c in assembly.components for p in c.points.values()), default=0.0)) - 6.0
    motor, out, _ = pair_components(tp.pair, tp.teeth, tp.module, axis, z)
    motor.name, out.name = DRIVER, OUTPUT
    taken = {c.name for c in assembly.components} & {DRIVER, OUTPUT}
    if taken:
        raise GearError("timing pair", "name", f"the assembly already has a component named {sorted(taken)[0]!r}")
    r, off = float(drv.ratio), float(drv.offset)
    conns = [c for c in assembly.connections if c is not drv]
    conns += [Fixed(DRIVER, free_phase=True), Fixed(OUTPUT, free_phase=True),
              Driver(DRIVER, 1.0, offset=-2 * np.pi * tp.phi0),
              Phase(OUTPUT, DRIVER, ratio=1.0, profile=tp.profile.radians),
              Phase(drv.component, OUTPUT, ratio=tp.direction * r, offset=off + 2 * np.pi * r * tp.t0)]
    return dataclasses.replace(assembly, name=f"{assembly.name} (timed)",
                               components=list(assembly.components) + [motor, out], connections=conns)
