"""A non-circular pair between the motor and the input crank that flattens the motor torque.

Beyond the paper (its future work: non-circular gears against torque fluctuations). The
motor turns at a constant speed nu (rev/s) with phase u (rev); the pair makes the crank's
design phase s = F(u) = u + g(u), g periodic with g(0) = 0, so one motor turn is one
design cycle and the average speed is unchanged. With q = a s the driver angle of the
design (a = 2 pi |ratio|) and its one-degree-of-freedom dynamics M(s), M'(s) = dM/dq,
G(s) (``dynamics.generalized``), q' = a F' nu and q'' = a F'' nu^2, power balance gives the
motor torque (N m)

    tau_m(u) = |ratio| F'(u) (M a F'' nu^2 + 1/2 M' a^2 F'^2 nu^2 + G) + friction.

g is the periodic cubic spline through knot values y_j at u_j = j / N (the same
interpolant ``PhaseProfile`` builds from its samples, so the written profile is exactly
the optimised one); F and its first three derivatives at the evaluation points are linear
in y. SLSQP minimises a smooth p-norm of tau_m, then its peak (an epigraph variable), with
analytic gradients (forward-mode for the curvature rules), keeping the
pair printable at centre distance A and module m: both pitch radii >= 2.25 m and both
pitch curves convex with radius of curvature >= 6 m (``noncircular.check_teeth``'s rules,
with a safety margin; concave stretches are not used).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize

from mechhw.design import sweep
from mechhw.design.assembly import Component, Driver, Fixed, Phase, Pin
from mechhw.design.gears.noncircular import MIN_EQUIVALENT_TEETH, NoncircularPair, PhaseProfile
from mechhw.design.mechanism_library import GEAR_THICKNESS, PLA_DENSITY
from mechhw.errors import AssemblyError, ProfileError

TWO_PI = 2.0 * np.pi
ROOT_MODULES = 2.25  # smallest pitch radius, in modules (room for the root)
MARGIN = 1.1  # the optimiser's limits are this much stricter than the final check
REPORT_POINTS = 720  # motor phases the torques before and after are reported at


@dataclasses.dataclass(frozen=True)
class CrankLoad:
    """The design's 1-DOF dynamics as periodic splines of its phase s (rev).

    ``M`` kg m^2, ``dM`` = dM/dq kg m^2/rad, ``G`` N m (each (T,) on s = k / T);
    ``ratio`` = |driver ratio| (q = 2 pi ratio s); ``friction_Nm`` of the drive, constant.
    """

    phases: np.ndarray
    M: np.ndarray
    dM: np.ndarray
    G: np.ndarray
    ratio: float = 1.0
    friction_Nm: float = 0.0

    def __post_init__(self):
        t = np.asarray(self.phases, float)
        if len(t) < 8 or abs(t[0]) > 1e-12 or not np.allclose(np.diff(t), 1.0 / len(t)):
            raise ValueError("CrankLoad needs >= 8 phases sampled uniformly over one cycle from 0")
        x = np.append(t, 1.0)
        y = np.stack([self.M, self.dM, self.G], -1)
        object.__setattr__(self, "_spl", CubicSpline(x, np.vstack([y, y[:1]]), bc_type="periodic"))

    def at(self, s):
        """(values (n, 3), d/ds (n, 3)) of (M, dM, G) at phases s (rev, any real)."""
        w = np.asarray(s, float) % 1.0
        return self._spl(w), self._spl(w, 1)

    def motor_torque(self, s, d1, d2, rps: float, grad: bool = False):
        """Motor torque (n,) N m at design phases s with F' = d1, F'' = d2 (n,) and motor speed
        ``rps``; with ``grad`` also its partials (n, 3) along (s, F', F'')."""
        a = TWO_PI * self.ratio
        v, vs = self.at(s)
        M, dM, G = v.T
        n2 = rps * rps
        load = M * a * d2 * n2 + 0.5 * dM * a * a * d1 * d1 * n2 + G
        tau = self.ratio * d1 * load + self.friction_Nm
        if not grad:
            return tau
        Ms, dMs, Gs = vs.T
        ts = self.ratio * d1 * (Ms * a * d2 * n2 + 0.5 * dMs * a * a * d1 * d1 * n2 + Gs)
        t1 = self.ratio * load + self.ratio * d1 * dM * a * a * d1 * n2
        t2 = self.ratio * d1 * M * a * n2
        return tau, np.stack([ts, t1, t2], -1)


def crank_load(phases, M, dM, G, ratio: float = 1.0, friction_Nm: float = 0.0) -> CrankLoad:
    """A CrankLoad from ``dynamics.generalized`` output (T,) on the uniform phases (T,) rev."""
    return CrankLoad(np.asarray(phases, float), np.asarray(M, float), np.asarray(dM, float),
                     np.asarray(G, float), float(abs(ratio)), float(friction_Nm))


class SplineBasis:
    """Periodic cubic spline g with g(0) = 0 and knot values y (N - 1,) at j / N, j = 1..N-1,
    evaluated at phases u (K,): ``B[k] (K, N - 1)`` maps y to the k-th derivative of g."""

    def __init__(self, knots: int, u):
        if knots < 4:
            raise ValueError("a flattening profile needs >= 4 knots")
        self.knots = int(knots)
        self.x = np.arange(knots + 1) / knots
        eye = np.vstack([np.zeros(knots - 1), np.eye(knots - 1), np.zeros(knots - 1)])
        spl = CubicSpline(self.x, eye, bc_type="periodic")
        self.u = np.asarray(u, float)
        w = self.u % 1.0
        self.B = [spl(w, k) for k in range(4)]

    def jet(self, y):
        """(F, F', F'', F''') (K,) each at the basis phases for knot values y."""
        g = [b @ y for b in self.B]
        return self.u + g[0], 1.0 + g[1], g[2], g[3]

    def profile(self, y) -> PhaseProfile:
        """The PhaseProfile through the knots: samples (j / N, j / N + y_j)."""
        xi = self.x[1:-1]
        return PhaseProfile(xi, xi + np.asarray(y, float))


class _Dual:
    """Forward-mode derivative: value (n,) and gradient (n, 3) along (F', F'', F''')."""

    __slots__ = ("v", "d")

    def __init__(self, v, d):
        self.v, self.d = v, d

    @staticmethod
    def of(x, k):
        d = np.zeros(x.shape + (3,))
        d[:, k] = 1.0
        return _Dual(x, d)

    def __add__(self, o):
        return _Dual(self.v + o.v, self.d + o.d) if isinstance(o, _Dual) else _Dual(self.v + o, self.d)

    __radd__ = __add__

    def __neg__(self):
        return _Dual(-self.v, -self.d)

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if isinstance(o, _Dual):
            return _Dual(self.v * o.v, self.d * o.v[:, None] + o.d * self.v[:, None])
        return _Dual(self.v * o, self.d * o)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, _Dual):
            return _Dual(self.v / o.v, (self.d * o.v[:, None] - o.d * self.v[:, None]) / (o.v * o.v)[:, None])
        return _Dual(self.v / o, self.d / o)

    def __rtruediv__(self, o):
        return _Dual(o / self.v, -o * self.d / (self.v * self.v)[:, None])

    def __pow__(self, p: float):
        return _Dual(self.v ** p, p * (self.v ** (p - 1))[:, None] * self.d)


def curvature_terms(distance: float, d1, d2, d3):
    """Per gear (1, 2): (D, S) of its polar pitch curve, each a _Dual along (F', F'', F''').

    For a polar curve r(theta): S = r^2 + r_theta^2 and D = r^2 + 2 r_theta^2 - r r_theta_theta,
    radius of curvature S^1.5 / D (convex where D > 0). Gear 1: r = A F' / (1 + F'), theta = 2 pi u
    up to sign; gear 2: R = A / (1 + F'), theta = 2 pi F.
    """
    A = distance
    f1, f2, f3 = (_Dual.of(np.asarray(x, float), k) for k, x in enumerate((d1, d2, d3)))
    p = f1 + 1.0
    r = A * f1 / p
    ru = A * f2 / (p * p)
    ruu = A * (f3 * p - 2.0 * f2 * f2) / (p ** 3)
    k2 = 1.0 / TWO_PI ** 2
    S1 = r * r + k2 * ru * ru
    D1 = r * r + 2.0 * k2 * ru * ru - k2 * r * ruu
    R = A / p
    Rt = -1.0 * ru / (TWO_PI * f1)
    Rtt = (-1.0 * ruu * f1 + ru * f2) * k2 / (f1 ** 3)
    S2 = R * R + Rt * Rt
    D2 = R * R + 2.0 * Rt * Rt - R * Rtt
    return (D1, S1), (D2, S2)


def printable_limits(distance: float, module: float, margin: float = MARGIN):
    """(F'_min, F'_max, rho_min mm): the pitch radii stay >= 2.25 m and curvature radii >= 6 m
    (times ``margin``). ProfileError (field ``distance``) when even two circles would not print."""
    rmin = ROOT_MODULES * module * margin
    rho = MIN_EQUIVALENT_TEETH / 2 * module * margin
    if distance / 2 < max(rmin, rho):
        raise ProfileError("flatten pair", "distance",
                           f"centre distance {distance:g} mm is too small for module {module:g} mm teeth: even two "
                           f"equal circles (radius {distance / 2:g} mm) curve tighter than "
                           f"{rho:.3g} mm; use a distance >= {2 * max(rmin, rho):.3g} mm or a smaller module")
    return rmin / (distance - rmin), (distance - rmin) / rmin, rho


@dataclasses.dataclass
class FlattenResult:
    """The optimised profile and the motor torque before and after, on ``u`` (K,) motor rev."""

    profile: PhaseProfile
    knots: np.ndarray  # (N - 1,) g at j / N
    u: np.ndarray  # (K,) motor phases, rev
    torque_before: np.ndarray  # (K,) N m, constant crank speed
    torque_after: np.ndarray  # (K,) N m, through the pair
    rps: float
    success: bool
    message: str
    iterations: int

    @property
    def peak_before(self) -> float:
        return float(np.abs(self.torque_before).max())

    @property
    def peak_after(self) -> float:
        return float(np.abs(self.torque_after).max())

    @property
    def rms_before(self) -> float:
        return float(np.sqrt(np.mean(self.torque_before ** 2)))

    @property
    def rms_after(self) -> float:
        return float(np.sqrt(np.mean(self.torque_after ** 2)))


def flatten(load: CrankLoad, rps: float, distance: float, module: float, knots: int = 16, per_piece: int = 4,
            start=None, maxiter: int = 150) -> FlattenResult:
    """Minimise the peak motor torque over a cycle at motor speed ``rps`` (rev/s) with a printable
    pair at centre distance ``distance`` and module ``module`` (mm). ``start``: knot values to begin at.

    A smooth p-norm of the torque (p = 8, then 32) is minimised first, then its peak. The
    torque is bounded at ``per_piece`` points per spline piece, the printability rules at
    ``per_piece + 1`` from the piece's start to its end (``NoncircularPair.check_teeth``
    checks the pair on a dense grid afterwards; MARGIN covers what falls between). The best
    printable iterate SLSQP visits is kept (one restart from it when SLSQP stops early),
    never one worse than the start.
    """
    if not rps > 0:
        raise ValueError("rps must be > 0")
    lo, hi, rho = printable_limits(distance, module)
    K = knots * per_piece
    basis = SplineBasis(knots, (np.arange(K) + 0.5) / K)
    # the rules at both ends of every piece too (the third derivative jumps at the knots)
    frac = np.linspace(1e-9, 1 - 1e-9, per_piece + 1)
    cbasis = SplineBasis(knots, ((np.arange(knots)[:, None] + frac[None]) / knots).ravel())
    B0, B1, B2, _ = basis.B
    C1, C2, C3 = cbasis.B[1:]
    n = knots - 1
    y0 = np.zeros(n) if start is None else np.asarray(start, float)
    tau0 = load.motor_torque(basis.u, np.ones(K), np.zeros(K), rps)
    scale = max(float(np.abs(tau0).max()), 1e-9)
    A = float(distance)

    def torque(y, grad=False):
        F, d1, d2, _ = basis.jet(y)
        out = load.motor_torque(F, d1, d2, rps, grad)
        if not grad:
            return out / scale
        tau, p = out
        return tau / scale, (p[:, 0:1] * B0 + p[:, 1:2] * B1 + p[:, 2:3] * B2) / scale

    def printable_raw(y, grad=False):
        _, d1, d2, d3 = cbasis.jet(y)
        (D1, S1), (D2, S2) = curvature_terms(A, d1, d2, d3)
        terms = [(D1, A ** 2), (S1 ** 1.5 - rho * D1, A ** 3), (D2, A ** 2), (S2 ** 1.5 - rho * D2, A ** 3)]
        val = np.concatenate([d1 - lo, hi - d1] + [t.v / s for t, s in terms])
        if not grad:
            return val
        jac = [C1, -C1] + [(t.d[:, 0:1] * C1 + t.d[:, 1:2] * C2 + t.d[:, 2:3] * C3) / s for t, s in terms]
        return val, np.vstack(jac)

    # rows of very different sizes (the curvature rows see the third derivative, ~ N^3 y) are
    # normalised by their gradient norm at the start
    row = 1.0 / np.maximum(np.linalg.norm(printable_raw(y0, True)[1], axis=1), 1e-12)

    def printable(y, grad=False):
        out = printable_raw(y, grad)
        return (out[0] * row, out[1] * row[:, None]) if grad else out * row

    def cons(x):
        t = torque(x[:n])
        return np.concatenate([x[n] - t, x[n] + t, printable(x[:n])])

    def cons_jac(x):
        _, J = torque(x[:n], True)
        _, P = printable(x[:n], True)
        one = np.ones((K, 1))
        return np.vstack([np.hstack([-J, one]), np.hstack([J, one]), np.hstack([P, np.zeros((len(P), 1))])])

    best = {"peak": float(np.abs(torque(y0)).max()) if printable(y0).min() >= -1e-9 else np.inf, "y": y0}

    def keep(x):
        y = x[:n]
        if printable(y).min() >= -1e-9:
            pk = float(np.abs(torque(y)).max())
            if pk < best["peak"]:
                best["peak"], best["y"] = pk, y.copy()

    def pnorm(y, p):
        t, J = torque(y, True)
        a = np.abs(t)
        m = a.max()
        val = m * np.mean((a / m) ** p) ** (1.0 / p)
        g = (val / m) ** (1 - p) * np.mean(((a / m) ** (p - 1) * np.sign(t))[:, None] * J, axis=0)
        return val, g

    res, it = None, 0
    for p in (8.0, 32.0):  # a smooth p-norm of the torque first: few constraints, a good start
        r = minimize(pnorm, best["y"], args=(p,), jac=True, method="SLSQP", callback=lambda y: keep(np.append(y, 0)),
                     constraints=[{"type": "ineq", "fun": printable, "jac": lambda y: printable(y, True)[1]}],
                     options={"maxiter": maxiter, "ftol": 1e-12})
        keep(np.append(r.x, 0))
        it += int(r.nit)
    c = np.zeros(n + 1)
    c[n] = 1.0
    for _ in range(2):
        y = best["y"]
        x0 = np.append(y, np.abs(torque(y)).max())
        res = minimize(lambda x: x[n], x0, jac=lambda x: c, method="SLSQP", callback=keep,
                       constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                       options={"maxiter": maxiter, "ftol": 1e-10})
        keep(res.x)
        it += int(res.nit)
        if res.success:
            break
    y = best["y"]
    u = np.arange(REPORT_POINTS) / REPORT_POINTS  # reported on a finer grid than the optimiser's
    F, d1, d2, _ = SplineBasis(knots, u).jet(y)
    one = np.ones_like(u)
    return FlattenResult(basis.profile(y), y, u, load.motor_torque(u, one, 0 * one, rps),
                         load.motor_torque(F, d1, d2, rps), float(rps), bool(res.success), str(res.message), it)


def pair_mass_properties(outline: np.ndarray, thickness: float, density: float):
    """Mass kg, centroid (2,) mm and polar moment about the centroid kg mm^2 of a plate whose
    outline (n, 2) mm is a simple polygon, ``thickness`` mm, ``density`` kg/mm^3."""
    x, y = outline[:, 0], outline[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    area = 0.5 * cr.sum()
    cx = ((x + xn) * cr).sum() / (6 * area)
    cy = ((y + yn) * cr).sum() / (6 * area)
    jz = ((x * x + x * xn + xn * xn + y * y + y * yn + yn * yn) * cr).sum() / 12.0  # about the origin
    m = density * thickness * abs(area)
    sign = 1.0 if area > 0 else -1.0
    return m, np.array([cx, cy]), density * thickness * (sign * jz - abs(area) * (cx * cx + cy * cy))



# ----- the pair in an assembly ---------------------------------------------------------------
MOTOR_GEAR, CRANK_GEAR = "flatten_motor", "flatten_crank"


def crank_axis(assembly, traj) -> tuple[Driver, np.ndarray]:
    """The input Driver and the world point (3,) mm its component turns about at phase 0: its
    own origin when it sits on a shaft, else the pin joining it to a fixed component."""
    drivers = assembly.drivers()
    if len(drivers) != 1:
        raise AssemblyError(f"{assembly.name}: needs exactly one driver connection, has {len(drivers)}")
    drv = drivers[0]
    name = drv.component
    names = list(traj.model.comp_names)
    idx = names.index(name)
    fixed = {c.name for c in assembly.components if c.fixed}
    fixed |= {c.component for c in assembly.connections if type(c) is Fixed and not c.free_phase}
    for c in assembly.connections:
        if type(c) is Fixed and c.component == name and c.free_phase:
            return drv, np.asarray(traj.states[0, idx, :3], float)
    R = sweep.rotations(traj.states[:1])[0]
    for c in assembly.connections:
        if type(c) is Pin and {c.a.component, c.b.component} & {name} and ({c.a.component, c.b.component} & fixed):
            other = c.b if c.a.component == name else c.a
            k = names.index(other.component)
            local = assembly.component(other.component).points[other.point]
            return drv, traj.states[0, k, :3] + R[k] @ local
    raise AssemblyError(f"{assembly.name}: cannot find the axis of the input crank '{name}' (no shaft and no pin "
                        f"to a fixed component)")


def _mirror(xy: np.ndarray) -> np.ndarray:
    """Mirror (n, 2) outlines in the x axis, keeping them counter-clockwise."""
    return (xy * np.array([1.0, -1.0]))[::-1].copy()


def physical_outlines(pair: NoncircularPair, teeth: int, module: float):
    """Toothed outlines (n, 2) of the motor gear (about its axis, at the origin) and the crank gear
    (about its axis, at (A, 0)), each in its body frame at phase 0, mm: the pair mirrored so that
    the crank gear turns counter-clockwise with the crank and the motor gear clockwise."""
    o1, o2 = pair.outlines(teeth, module)
    return _mirror(o1), _mirror(o2)


def pair_components(pair: NoncircularPair, teeth: int, module: float, axis, z: float,
                    thickness: float = GEAR_THICKNESS, density: float = PLA_DENSITY):
    """The two gears as Components (mm, kg): the crank gear on ``axis`` (x, y) at depth z, the motor
    gear at ``axis - (A, 0)``. Masses from the toothed outlines as plates of ``thickness`` mm.
    The crank gear carries its real centre of mass and inertia; the motor gear, which turns at
    constant speed, is given its centre of mass on its axis. Returns (motor, crank, unbalance N m:
    the weight torque bound m g e of the motor gear's true centroid offset e)."""
    o1, o2 = physical_outlines(pair, teeth, module)
    m1, c1, j1 = pair_mass_properties(o1, thickness, density)
    m2, c2, j2 = pair_mass_properties(o2, thickness, density)
    ax = np.array([axis[0], axis[1], z], float)
    r1, r2 = pair.radii(0.0)
    motor = Component(MOTOR_GEAR, points={"O": np.zeros(3), "contact": np.array([float(r1), 0.0, 0.0])},
                      position=ax - np.array([pair.distance, 0.0, 0.0]), mass=m1, com=np.zeros(3),
                      inertia=np.array([0.0, 0.0, j1 + m1 * float(c1 @ c1)]))
    crank = Component(CRANK_GEAR, points={"O": np.zeros(3), "contact": np.array([-float(r2), 0.0, 0.0])},
                      position=ax, mass=m2, com=np.array([c2[0], c2[1], 0.0]), inertia=np.array([0.0, 0.0, j2]))
    return motor, crank, float(m1 * 9.81 * np.hypot(*c1) * 1e-3)


def with_crank_gear(assembly, drv: Driver, crank_gear: Component):
    """``assembly`` plus the crank-side gear on a shaft, keyed to the driver's component (the
    driver unchanged): the load the motor sees through the pair."""
    r, off = float(drv.ratio), float(drv.offset)
    conns = list(assembly.connections) + [Fixed(crank_gear.name, free_phase=True),
                                          Phase(crank_gear.name, drv.component, ratio=1.0 / r, offset=-off / r)]
    return dataclasses.replace(assembly, components=list(assembly.components) + [crank_gear], connections=conns)


def insert_pair(assembly, drv: Driver, motor: Component, crank_gear: Component, profile: PhaseProfile):
    """The flattened design: the driver moves to the motor gear; the crank gear follows the profile
    (file form: an increasing map, alpha_crank_gear = 2 pi F(alpha_motor / 2 pi), though the printed
    motor gear turns the other way); the old driver's component is keyed to the crank gear."""
    taken = {c.name for c in assembly.components} & {motor.name, crank_gear.name}
    if taken:
        raise AssemblyError(f"{assembly.name}: already has a component named {sorted(taken)[0]!r}")
    conns = [c for c in assembly.connections if c is not drv]
    conns += [Fixed(motor.name, free_phase=True), Fixed(crank_gear.name, free_phase=True), Driver(motor.name, 1.0, 0.0),
              Phase(crank_gear.name, motor.name, ratio=1.0, profile=profile.radians),
              Phase(drv.component, crank_gear.name, ratio=float(drv.ratio), offset=float(drv.offset))]
    return dataclasses.replace(assembly, name=f"{assembly.name} (flattened)",
                               components=list(assembly.components) + [motor, crank_gear], connections=conns)
