"""A crank plant co-simulated in MuJoCo: motor torque in, the mechanism's motion out.

``World`` takes MJCF text (``mechhw export mjcf`` writes one from a design) and the name of
the crank's hinge; it never sees the design itself, so a simulated device turning it tests
mechhw's dynamics model against an engine that is not ours. It implements the
``plant.CrankPlant`` protocol (``attach``, ``step``, ``q``, ``w``): units SI, crank angle
``q`` in rad from the model's reference pose (phase 0 of an exported design).

Mechanical imperfections (device file ``[sim]`` names) live in the MuJoCo model:

* ``coulomb_friction_Nm`` and ``binding = [{phase, width, torque_Nm}]``: dry friction of
  the crank joint (MuJoCo ``frictionloss``); a binding adds ``torque_Nm`` while the crank
  phase (rev) is within ``width / 2`` of ``phase``;
* ``viscous_friction_Nm_s``: crank joint ``damping`` (N m s/rad), integrated implicitly;
* ``backlash_deg``: a rotor joint for the motor side, coupled to the crank by a tendon
  ``rotor - crank`` limited to +-backlash/2; the motor's torque, armature and friction act
  on the rotor. ``q``/``w`` are then the rotor's (what the motor's encoder reads) and
  ``crank_q``/``crank_w`` the mechanism's.

A non-circular gear pair (``files.mjcf`` stores its profile in ``<custom><numeric
name="mechhw_profile_EQ">``) is re-linearized at the current pose before every MuJoCo step
and every kinematics query (``_Profile``).

``torque_noise_Nm`` adds seeded Gaussian noise to the motor torque at every MuJoCo step, so
a run is deterministic for its seed. ``required_torque`` is MuJoCo's inverse dynamics at a
constant crank speed, loops closed; ``track`` turns the crank at constant speed forward in
time and records the torque that takes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np

from mechhw.errors import InputError, require

TWO_PI = 2.0 * math.pi
ROTOR, PLAY, DRIVE, HOLD = "mechhw_rotor", "mechhw_play", "mechhw_drive", "mechhw_hold"
HOLD_TIMECONST = 2e-3  # s, solref of the constant-speed hold
PROFILE_PREFIX = "mechhw_profile_"  # <numeric> holding a non-circular coupling (files.mjcf writes it)


class _Profile:
    """A non-circular gear coupling ``theta_a = k theta_b + p(theta_b)`` (rad from the
    reference pose), p periodic over one turn: MuJoCo's joint equality is a polynomial, so
    it is re-linearized at the current theta_b before every use (``polycoef`` c0, c1)."""

    def __init__(self, eq_id: int, qadr_b: int, data: np.ndarray):
        from scipy.interpolate import CubicSpline

        self.eq_id, self.qadr_b = eq_id, qadr_b
        self.k, p = float(data[0]), np.asarray(data[1:], float)
        self.n = len(p)
        self.h = TWO_PI / self.n
        th = self.h * np.arange(self.n + 1)
        # (n, 4) cubic coefficients per interval, as Python floats: read one row per step
        self.c = CubicSpline(th, np.append(p, p[0]), bc_type="periodic").c.T.tolist()

    def coef(self, x: float) -> tuple[float, float]:
        """(c0, c1) of ``theta_a = c0 + c1 theta_b``, tangent to the profile at theta_b = x (rad)."""
        u = x % TWO_PI
        i = int(u / self.h)
        i = i if i < self.n else self.n - 1
        t = u - i * self.h
        a, b, c, d = self.c[i]
        g = self.k * x + ((a * t + b) * t + c) * t + d
        dg = self.k + (3 * a * t + 2 * b) * t + c
        return g - dg * x, dg


@dataclasses.dataclass
class Binding:
    """A phase window where the mechanism binds: extra dry friction ``torque_Nm`` (N m)
    while ``|crank phase - phase| <= width / 2`` (revolutions, wrapped)."""

    phase: float
    width: float
    torque_Nm: float


def _mujoco():
    return require("mujoco", "sim")


def _augment(xml: str, crank_joint: str, backlash_rad: float, rotor_inertia: float) -> str:
    """The model with a drive motor, a hold constraint and, with backlash, a rotor joint."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise InputError("<mjcf>", "xml", f"not MJCF XML: {e}") from None
    if not any(j.get("name") == crank_joint for j in root.iter("joint")):
        raise InputError("<mjcf>", "crank_joint", f"no joint named {crank_joint!r}")
    world = root.find("worldbody")
    driven = crank_joint
    if backlash_rad > 0:
        rotor = ET.SubElement(world, "body", name=ROTOR)
        ET.SubElement(rotor, "joint", name=ROTOR, type="hinge", axis="0 0 1")
        ET.SubElement(rotor, "inertial", pos="0 0 0", mass="1e-3",
                      diaginertia=" ".join([f"{rotor_inertia:.12g}"] * 3))
        tendon = root.find("tendon")
        if tendon is None:
            tendon = ET.SubElement(root, "tendon")
        fx = ET.SubElement(tendon, "fixed", name=PLAY, limited="true",
                           range=f"{-backlash_rad / 2:.12g} {backlash_rad / 2:.12g}",
                           solreflimit="0.002 1", solimplimit="0.99999 0.99999 1e-5 0.5 2")
        ET.SubElement(fx, "joint", joint=ROTOR, coef="1")
        ET.SubElement(fx, "joint", joint=crank_joint, coef="-1")
        driven = ROTOR
    act = root.find("actuator")
    if act is None:
        act = ET.SubElement(root, "actuator")
    ET.SubElement(act, "motor", name=DRIVE, joint=driven, gear="1")
    eq = root.find("equality")
    if eq is None:
        eq = ET.SubElement(root, "equality")
    ET.SubElement(eq, "joint", name=HOLD, joint1=driven, polycoef="0 0 0 0 0", active="false",
                  solref=f"{HOLD_TIMECONST} 1", solimp="0.9999 0.9999 1e-4 0.5 2")
    return ET.tostring(root, encoding="unicode")


class World:
    """MuJoCo plant behind a simulated motor (``plant.CrankPlant``); see the module docstring.

    ``timestep`` (s) overrides the model's (at most 1e-3: >= 1 kHz); each ``step(dt)`` is
    split into equal MuJoCo steps no longer than it.
    """

    def __init__(self, xml: str, crank_joint: str, *, timestep: float | None = None, seed: int = 0,
                 coulomb_friction_Nm: float = 0.0, viscous_friction_Nm_s: float = 0.0, backlash_deg: float = 0.0,
                 binding=(), torque_noise_Nm: float = 0.0, rotor_inertia_kgm2: float = 1e-5):
        mj = _mujoco()
        for name, v in (("coulomb_friction_Nm", coulomb_friction_Nm), ("viscous_friction_Nm_s", viscous_friction_Nm_s),
                        ("backlash_deg", backlash_deg), ("torque_noise_Nm", torque_noise_Nm)):
            if not (math.isfinite(v) and v >= 0):
                raise InputError("<sim>", name, f"must be a number >= 0, got {v!r}")
        self.binding = []
        for k, b in enumerate(binding):
            try:
                b = b if isinstance(b, Binding) else Binding(**b)
                ok = all(math.isfinite(float(x)) for x in (b.phase, b.width, b.torque_Nm))
            except (TypeError, ValueError):
                ok = False
            if not ok or not (b.width > 0 and b.torque_Nm >= 0):
                raise InputError("<sim>", f"binding[{k}]", "needs {phase, width > 0, torque_Nm >= 0} (rev, rev, N m)")
            self.binding.append(b)
        self.backlash = math.radians(backlash_deg)
        self.mj = mj
        self.model = mj.MjModel.from_xml_string(_augment(xml, crank_joint, self.backlash, rotor_inertia_kgm2))
        self.data = mj.MjData(self.model)
        m = self.model
        if timestep is not None:
            m.opt.timestep = float(timestep)
        self.max_dt = min(float(m.opt.timestep), 1e-3)
        # stepping: MuJoCo's choice (sparse from 60 dofs: ema_walk steps 20 % faster); the
        # kinematics here read efc_J as a dense matrix and switch to it while they do
        m.opt.jacobian = mj.mjtJacobian.mjJAC_AUTO
        self.crank_dof = int(m.jnt_dofadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, crank_joint)])
        self.crank_qadr = int(m.jnt_qposadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, crank_joint)])
        if self.backlash > 0:
            jr = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, ROTOR)
            self.in_dof, self.in_qadr = int(m.jnt_dofadr[jr]), int(m.jnt_qposadr[jr])
        else:
            self.in_dof, self.in_qadr = self.crank_dof, self.crank_qadr
        self.drive_id = mj.mj_name2id(m, mj.mjtObj.mjOBJ_ACTUATOR, DRIVE)
        self.hold_id = mj.mj_name2id(m, mj.mjtObj.mjOBJ_EQUALITY, HOLD)
        self.coulomb, self.viscous = float(coulomb_friction_Nm), float(viscous_friction_Nm_s)
        self.noise = float(torque_noise_Nm)
        self.rng = np.random.default_rng(seed)
        self.armature = 0.0
        self.time = 0.0  # simulated s
        # dry friction as stiff as the hold (MuJoCo's default 0.02 s lets a stopped crank creep)
        m.dof_solref[:] = (HOLD_TIMECONST, 1.0)
        m.dof_solimp[:, :3] = (0.9999, 0.9999, 1e-4)
        self._base_damping = m.dof_damping.copy()
        self._base_friction = m.dof_frictionloss.copy()
        self._base_armature = m.dof_armature.copy()
        self._base_M0 = m.dof_M0.copy()
        self.profiles = []
        for k in range(m.nnumeric):
            name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_NUMERIC, k)
            if name and name.startswith(PROFILE_PREFIX):
                eq = mj.mj_name2id(m, mj.mjtObj.mjOBJ_EQUALITY, name[len(PROFILE_PREFIX):])
                if eq < 0 or m.eq_type[eq] != mj.mjtEq.mjEQ_JOINT or m.numeric_size[k] < 5:
                    raise InputError("<mjcf>", name, "names no joint coupling, or holds fewer than 4 samples")
                adr = m.numeric_adr[k]
                data = m.numeric_data[adr: adr + m.numeric_size[k]]
                self.profiles.append(_Profile(eq, int(m.jnt_qposadr[m.eq_obj2id[eq]]), data))
                m.eq_data[eq, 2:5] = 0.0  # the tangent line only
        self._views = (self.data.qpos, m.qpos0, m.eq_data)
        self._set_losses(0.0, 0.0)
        self._follow_profiles()
        mj.mj_forward(m, self.data)

    # ----- CrankPlant ----------------------------------------------------------------------
    @property
    def q(self) -> float:
        """Motor-side crank angle (rad): the crank's, or the rotor's with backlash."""
        return float(self.data.qpos[self.in_qadr])

    @q.setter
    def q(self, rad: float) -> None:
        """Move the motor side to ``rad`` (the mechanism follows on its branch, speed kept)."""
        self.place(rad - (self.q - self.crank_q), self.crank_w)

    @property
    def w(self) -> float:
        return float(self.data.qvel[self.in_dof])

    @property
    def crank_q(self) -> float:
        """The mechanism's crank angle (rad), 0 at the reference pose."""
        return float(self.data.qpos[self.crank_qadr])

    @property
    def crank_w(self) -> float:
        return float(self.data.qvel[self.crank_dof])

    @property
    def phase(self) -> float:
        """Crank revolutions since the reference pose."""
        return self.crank_q / TWO_PI

    def attach(self, armature_kgm2: float, q0_rad: float, w0_rad_s: float) -> None:
        """Couple the motor's reflected inertia to the motor-side joint; start at q0, w0."""
        self.armature = float(armature_kgm2)
        self.model.dof_armature[:] = self._base_armature
        self.model.dof_armature[self.in_dof] += self.armature
        # a "simple" body's mass matrix is read from dof_M0 (fixed at compile time), not rebuilt
        self.model.dof_M0[:] = self._base_M0
        if self.model.dof_simplenum[self.in_dof]:
            self.model.dof_M0[self.in_dof] += self.armature
        self.place(q0_rad - (self.q - self.crank_q), w0_rad_s)

    def step(self, dt_s: float, drive_Nm: float, damping_Nms: float = 0.0, coulomb_Nm: float = 0.0) -> None:
        """Advance ``dt_s`` simulated seconds under the motor torque
        ``drive_Nm - damping_Nms w - coulomb_Nm sign(w)`` on the motor-side joint (N m)."""
        n = max(1, math.ceil(dt_s / self.max_dt - 1e-9))
        m, d = self.model, self.data
        m.opt.timestep = dt_s / n
        for _ in range(n):
            self._set_losses(damping_Nms, coulomb_Nm)
            self._follow_profiles()
            d.ctrl[self.drive_id] = drive_Nm + (self.rng.normal(0.0, self.noise) if self.noise else 0.0)
            self.mj.mj_step(m, d)
        d.ctrl[self.drive_id] = 0.0
        self.time += dt_s

    # ----- imperfections ---------------------------------------------------------------------
    def binding_torque(self, phase_rev) -> np.ndarray:
        """Extra dry friction (N m) of the bindings at crank phases (any shape, rev)."""
        ph = np.asarray(phase_rev, float)
        out = np.zeros_like(ph)
        for b in self.binding:
            off = (ph - b.phase + 0.5) % 1.0 - 0.5
            out = out + np.where(np.abs(off) <= b.width / 2, b.torque_Nm, 0.0)
        return out

    def _follow_profiles(self) -> None:
        """Re-linearize each non-circular coupling at the current pose (exact there: value
        and Jacobian, which is all MuJoCo evaluates of a constraint in a step)."""
        if not self.profiles:
            return
        q, q0, eq = self._views  # MuJoCo builds a new array view per attribute access: cached
        for p in self.profiles:
            eq[p.eq_id, :2] = p.coef(q[p.qadr_b] - q0[p.qadr_b])

    def _set_losses(self, motor_damping: float, motor_coulomb: float) -> None:
        """Crank-joint friction (with bindings at the current phase) plus the motor's terms."""
        m, c, i = self.model, self.crank_dof, self.in_dof
        dry = self._base_friction[c] + self.coulomb
        if self.binding:
            dry += float(self.binding_torque(self.phase))
        visc = self._base_damping[c] + self.viscous
        if i == c:
            m.dof_frictionloss[c] = dry + motor_coulomb
            m.dof_damping[c] = visc + motor_damping
        else:
            m.dof_frictionloss[c], m.dof_damping[c] = dry, visc
            m.dof_frictionloss[i] = self._base_friction[i] + motor_coulomb
            m.dof_damping[i] = self._base_damping[i] + motor_damping

    # ----- kinematics on MuJoCo's own constraints -------------------------------------------
    def _eq_rows(self):
        """Residual (k,) and Jacobian (k, nv) of the active equality constraints."""
        d, mj, m = self.data, self.mj, self.model
        self._follow_profiles()
        with self._dense():
            mj.mj_forward(m, d)
            nv = m.nv
            rows = np.flatnonzero(d.efc_type[: d.nefc] == mj.mjtConstraint.mjCNSTR_EQUALITY)
            J = d.efc_J[: d.nefc * nv].reshape(d.nefc, nv)[rows]
            return d.efc_pos[rows].copy(), J.copy()

    @contextlib.contextmanager
    def _dense(self):
        """Dense constraint Jacobians (``efc_J`` as nefc x nv) inside the block."""
        m = self.model
        saved = m.opt.jacobian
        m.opt.jacobian = self.mj.mjtJacobian.mjJAC_DENSE
        try:
            yield
        finally:
            m.opt.jacobian = saved

    def _free(self) -> np.ndarray:
        return np.array([i for i in range(self.model.nv) if i not in (self.crank_dof, self.in_dof)], int)

    def place(self, q_rad: float, w_rad_s: float = 0.0, step_rad: float = math.radians(5.0)) -> None:
        """Put the crank at ``q_rad`` with the loops closed, all turning at crank speed ``w_rad_s``.

        A rotor (backlash) keeps its offset from the crank. Moves in steps of at most
        ``step_rad`` from the current pose, projecting the other joints onto MuJoCo's
        equality constraints (Gauss-Newton) after each, so the mechanism stays on its
        branch. Velocities are set in the constraints' null space.
        """
        d = self.data
        q0 = self.crank_q
        n = max(1, math.ceil(abs(q_rad - q0) / step_rad))
        for k in range(1, n + 1):
            self._set_crank(q0 + (q_rad - q0) * k / n)
            self._project()
        d.qvel[:] = self.velocity_basis() * w_rad_s
        self.mj.mj_forward(self.model, d)

    def _set_crank(self, q: float) -> None:
        """Crank angle q (rad); a rotor keeps its offset in the backlash gap."""
        d = self.data
        offset = d.qpos[self.in_qadr] - d.qpos[self.crank_qadr]
        d.qpos[self.crank_qadr] = q
        d.qpos[self.in_qadr] = q + offset

    def _project(self, tol: float = 1e-13, maxit: int = 30) -> None:
        free = self._free()
        m, d = self.model, self.data
        for _ in range(maxit):
            r, J = self._eq_rows()
            if not len(r) or np.max(np.abs(r)) < tol or not len(free):
                return
            dq = np.zeros(m.nv)
            dq[free] = -np.linalg.lstsq(J[:, free], r, rcond=1e-10)[0]
            self.mj.mj_integratePos(m, d.qpos, dq, 1.0)
        r, _ = self._eq_rows()
        if len(r) and np.max(np.abs(r)) > 1e-9:
            raise InputError("<mjcf>", "equality", f"cannot close the loops at crank {self.crank_q:.4f} rad "
                                                   f"(residual {np.max(np.abs(r)):.3g})")

    def velocity_basis(self) -> np.ndarray:
        """dq/dq_crank (nv,) at the current pose: the joint speeds per unit crank speed."""
        _, J = self._eq_rows()
        free = self._free()
        v = np.zeros(self.model.nv)
        v[self.crank_dof] = v[self.in_dof] = 1.0
        if len(free) and len(J):
            v[free] = -np.linalg.lstsq(J[:, free], J[:, [self.crank_dof]].ravel()
                                       + (J[:, self.in_dof] if self.in_dof != self.crank_dof else 0.0),
                                       rcond=1e-10)[0]
        return v

    def loop_error(self) -> float:
        """Largest equality-constraint residual now (m for loops, rad for gear couplings)."""
        r, _ = self._eq_rows()
        return float(np.max(np.abs(r))) if len(r) else 0.0

    def closure_error(self) -> tuple[float, float]:
        """Largest residuals now: of the loops (``connect``/``weld``, m) and of the gear
        couplings (``joint`` equalities but the hold, rad)."""
        r, _ = self._eq_rows()
        d, m = self.data, self.model
        rows = np.flatnonzero(d.efc_type[: d.nefc] == self.mj.mjtConstraint.mjCNSTR_EQUALITY)
        ids = d.efc_id[rows]
        joint = (m.eq_type[ids] == self.mj.mjtEq.mjEQ_JOINT) & (ids != self.hold_id)
        loops = ~joint & (ids != self.hold_id)
        big = lambda x: float(np.max(np.abs(x))) if len(x) else 0.0  # noqa: E731
        return big(r[loops]), big(r[joint])

    # ----- inverse dynamics and constant-speed runs -------------------------------------------
    def required_torque(self, rpm: float, steps: int = 360, h: float = 1e-4, phases=None):
        """Crank torque (T,) N m that turns the mechanism at constant ``rpm``, at crank phases
        (T,) rev (``phases``, or ``k / steps`` over one turn); MuJoCo's inverse dynamics with
        the loops closed. Returns (phases, torque).

        Per phase: pose on MuJoCo's constraints, joint speeds in their null space, joint
        accelerations by central differences (+-h rad of crank) of that null space; then
        ``mj_inverse`` with constraints off gives the tree's generalized forces f, and
        ``f = e_crank tau + J_eq^T lambda`` is solved for tau (exact, least squares). The
        crank's dry friction (Coulomb + binding) and damping are added at the speed's sign.
        The world is left where it was.
        """
        mj, m, d = self.mj, self.model, self.data
        saved = (d.qpos.copy(), d.qvel.copy(), self.time)
        w = TWO_PI * rpm / 60.0
        phases = np.arange(steps) / steps if phases is None else np.asarray(phases, float).ravel()
        out = np.empty(len(phases))
        self._set_losses(0.0, 0.0)
        self.place(0.0)
        for k, ph in enumerate(phases):
            qc = TWO_PI * ph
            self.place(qc)
            q_mid = d.qpos.copy()
            vs = []
            for dq in (h, -h):
                self._set_crank(qc + dq)
                self._project()
                vs.append(self.velocity_basis())
                d.qpos[:] = q_mid
            v = self.velocity_basis()
            _, J = self._eq_rows()
            d.qvel[:] = v * w
            d.qacc[:] = (vs[0] - vs[1]) / (2 * h) * w * w
            flags = m.opt.disableflags
            m.opt.disableflags = flags | mj.mjtDisableBit.mjDSBL_CONSTRAINT
            mj.mj_inverse(m, d)
            m.opt.disableflags = flags
            f = d.qfrc_inverse.copy()
            rotor = 0.0
            if self.in_dof != self.crank_dof:  # the rotor turns with the crank, at the stop
                rotor, f[self.in_dof] = f[self.in_dof], 0.0
            A = np.concatenate([np.eye(m.nv)[:, [self.crank_dof]], J.T], axis=1)
            tau = np.linalg.lstsq(A, f, rcond=1e-12)[0][0] + rotor
            dry = self.coulomb + float(self.binding_torque(ph)) + self._base_friction[self.crank_dof]
            out[k] = tau + (math.copysign(dry, w) if w else 0.0)
        d.qpos[:], d.qvel[:] = saved[0], saved[1]
        mj.mj_forward(m, d)
        return phases, out

    def track(self, rpm: float, duration_s: float, dt_s: float | None = None):
        """Turn the motor-side joint at constant ``rpm`` from where it is, for ``duration_s``.

        The joint is held on ``q0 + w t`` by a stiff equality constraint that MuJoCo solves
        with the rest of the model; returns time (n,) s, crank phase (n,) rev, crank speed
        (n,) rev/s and the torque (n,) N m the constraint applied: what a perfect speed
        controller would have to supply, friction and binding included.
        """
        mj, m, d = self.mj, self.model, self.data
        dt = dt_s or self.max_dt
        m.opt.timestep = dt
        w = TWO_PI * rpm / 60.0
        if self.in_dof == self.crank_dof:
            self.place(self.crank_q, w)  # start on the cycle at speed: no start-up transient
        else:
            d.qvel[self.in_dof] = w  # the rotor turns; the crank follows when the gap closes
        q0 = self.q
        n = int(round(duration_s / dt))
        t, ph, sp, tq = (np.empty(n) for _ in range(4))
        d.eq_active[self.hold_id] = 1
        nv = m.nv
        try:
            with self._dense():  # efc_J read as nefc x nv below
                for k in range(n):
                    self._set_losses(0.0, 0.0)
                    # the soft hold lags a ramp by 2 x its time constant: aim that far ahead
                    m.eq_data[self.hold_id, 0] = q0 + w * (k * dt + 2 * HOLD_TIMECONST) - m.qpos0[self.in_qadr]
                    t[k], ph[k], sp[k] = self.time, self.phase, self.crank_w / TWO_PI
                    self._follow_profiles()
                    mj.mj_step(m, d)  # forces of the state at t[k], then the step
                    rows = np.flatnonzero((d.efc_type[: d.nefc] == mj.mjtConstraint.mjCNSTR_EQUALITY)
                                          & (d.efc_id[: d.nefc] == self.hold_id))
                    J = d.efc_J[: d.nefc * nv].reshape(d.nefc, nv)[rows, self.in_dof]
                    tq[k] = float(J @ d.efc_force[rows])
                    self.time += dt
        finally:
            d.eq_active[self.hold_id] = 0
        return t, ph, sp, tq
