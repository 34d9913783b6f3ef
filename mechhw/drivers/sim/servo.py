"""One simulated X-series servo: control-table memory, firmware behaviour, physics.

No I/O: the bus shell (``dxl_server``) hands it decoded requests with a time stamp.
Time comes from the caller (``advance(t)``, seconds on any monotonic clock), so tests
step it without sleeping. Physics integrates in fixed sub-steps of ``dt`` seconds: the
motor's torque goes to a crank plant (``plant.CrankPlant``: the built-in load model, or a
co-simulated world) and the crank's motion comes back from it.

Controller model (a plausible stand-in, not ROBOTIS firmware): velocity loop
``V = Ke w_ref + Kp (w_ref - w) + Ki ∫(w_ref - w)`` with gains scaled by the Velocity
P/I Gain items relative to their defaults; position loop ``w_ref = v_profile + Kpp (p_ref - p)``
scaled by Position P Gain. PWM and current limits clamp the output.
"""

from __future__ import annotations

import dataclasses
import math
import threading

from mechhw.drivers.dynamixel import protocol as P
from mechhw.drivers.dynamixel import table as T
from mechhw.drivers.sim.motor import TWO_PI, DCMotor, Friction, OverloadMonitor, Profile, Thermal
from mechhw.drivers.sim.plant import CrankPlant, as_plant

TABLE_EXTENT = 661  # bytes addressable by READ (X series, up to the indirect data area)

HW_VOLTAGE = 1 << 0
HW_OVERHEAT = 1 << 2
HW_ENCODER = 1 << 3
HW_SHOCK = 1 << 4
HW_OVERLOAD = 1 << 5


@dataclasses.dataclass
class ServoParams:
    """Simulation knobs that are not in the control table (SI units)."""

    supply_V: float = 12.0
    dt: float = 0.0005  # physics sub-step, s
    friction: Friction = dataclasses.field(default_factory=lambda: Friction(0.05, 0.005))  # gearbox
    overload_fraction: float = 0.8  # of stall torque at supply_V
    overload_time_s: float = 1.5
    thermal: Thermal = dataclasses.field(default_factory=Thermal)
    vel_bandwidth: float = 3.0  # velocity P gain = vel_bandwidth * Ke at the default gain item
    vel_integral_time: float = 0.02  # s, at the default I gain item
    pos_gain: float = 40.0  # 1/s at the default Position P Gain
    zero_offset_rad: float = 0.0  # crank angle the encoder reads at the mechanism's phase 0 ([sim] zero_offset_deg)
    torque_constant_Nm_per_A: float | None = None  # true Kt at the output shaft; None: from the datasheet


class ServoSim:
    """A simulated servo on the bus. Thread-safe: every public method takes ``lock``.

    ``plant``: what the servo horn turns, a ``CrankPlant`` or a ``load(phase_rev,
    speed_rps)`` callable (N m at the crank), None for a free crank; ``ratio`` servo output
    revs per crank rev and ``direction`` (+1/-1) map the output shaft to the crank.
    """

    def __init__(self, model: T.Model | str = "XM430-W350", dxl_id: int = 1, baud: int = 1_000_000,
                 plant=None, ratio: float = 1.0, direction: int = 1, params: ServoParams | None = None,
                 t0: float = 0.0):
        self.model = T.model_by_name(model) if isinstance(model, str) else model
        self.params = params or ServoParams()
        self.motor = DCMotor.from_spec(self.model.spec)
        if self.params.torque_constant_Nm_per_A is not None:
            self.motor.Kt = float(self.params.torque_constant_Nm_per_A)
        self.ratio, self.direction = float(ratio), int(direction)
        self._s = self.direction * self.ratio  # shaft angle = s * crank angle
        self.plant: CrankPlant = as_plant(plant)
        self.plant.attach(self.motor.J * self._s**2, 0.0, 0.0)
        self.lock = threading.RLock()
        self.mem = bytearray(TABLE_EXTENT)
        # per item name: (first byte, end byte, signed, lowest, highest value); get/set run
        # some twenty times per physics sub-step, so the lookups are done once here
        self._slots = {}
        for it in self.model.items:
            lim = 1 << (8 * it.size - (1 if it.signed else 0))
            self._slots[it.name] = (it.addr, it.addr + it.size, it.signed, -lim if it.signed else 0, lim - 1)
        self._factory(keep_id=False, keep_baud=False)
        self.set("ID", dxl_id)
        self.set("Baud Rate", {v: k for k, v in T.BAUD_RATES.items()}[baud])
        self.t = t0
        self.t_boot = t0
        self.V = 0.0  # terminal voltage, V
        self.I = 0.0  # A
        self.tau = 0.0  # motor torque, N m
        self._boot_reset()
        self.registered: tuple[int, bytes] | None = None
        self.last_comm = t0
        self.watchdog_tripped = False
        self.encoder_fault = False  # settable by tests
        #: set to a list to record (t s, shaft angle rad) after every advance: ground truth
        self.history: list[tuple[float, float]] | None = None

    # ----- the shaft, from the plant's crank ----------------------------------------------
    @property
    def theta(self) -> float:
        """Output shaft angle, rad (continuous, physical)."""
        return self._s * (self.plant.q + self.params.zero_offset_rad)

    @theta.setter
    def theta(self, rad: float) -> None:
        self.plant.q = rad / self._s - self.params.zero_offset_rad

    @property
    def w(self) -> float:
        """Output shaft speed, rad/s."""
        return self._s * self.plant.w

    # ----- control-table memory -------------------------------------------------------
    def _slot(self, name: str) -> tuple:
        try:
            return self._slots[name]
        except KeyError:
            self.model.item(name)  # raises the KeyError naming the model and the item
            raise

    def get(self, name: str) -> int:
        a, b, signed, _, _ = self._slot(name)
        return int.from_bytes(self.mem[a:b], "little", signed=signed)

    def set(self, name: str, value: int) -> None:
        """Set an item regardless of access rules (the firmware's own writes), clamped to its range."""
        a, b, signed, lo, hi = self._slot(name)
        self.mem[a:b] = max(lo, min(int(value), hi)).to_bytes(b - a, "little", signed=signed)

    def _factory(self, keep_id: bool, keep_baud: bool) -> None:
        saved = {n: self.get(n) for n, keep in (("ID", keep_id), ("Baud Rate", keep_baud)) if keep}
        self.mem[:] = bytes(TABLE_EXTENT)
        for it in self.model.items:
            self.mem[it.addr: it.addr + it.size] = it.encode(it.default)
        for n, v in saved.items():
            self.set(n, v)

    def _ram_defaults(self) -> None:
        for it in self.model.items:
            if not it.eeprom:
                self.mem[it.addr: it.addr + it.size] = it.encode(it.default)

    def _boot_reset(self) -> None:
        """Power-up / reboot: RAM to defaults, position counted within one turn."""
        self._ram_defaults()
        self.pos_offset = math.floor(self.theta / TWO_PI) * TWO_PI  # counter origin, rad
        self.vel_int = 0.0
        self.profile = Profile()
        self.profile.reset(self.theta, 0.0)
        self.hw_error = 0
        self.overload = OverloadMonitor(self.params.overload_fraction * self.motor.stall_torque(self.params.supply_V),
                                        self.params.overload_time_s)
        self.watchdog_tripped = False
        self._goal_pos_rad = self.theta
        self._update_present()

    # ----- derived values ---------------------------------------------------------------
    @property
    def dxl_id(self) -> int:
        return self.get("ID")

    @property
    def baud(self) -> int:
        return T.BAUD_RATES.get(self.get("Baud Rate"), 57600)

    @property
    def torque_on(self) -> bool:
        return self.get("Torque Enable") == 1

    @property
    def return_delay_s(self) -> float:
        return self.get("Return Delay Time") * 2e-6

    def error_byte(self, err: int = 0) -> int:
        return err | (P.ERR_ALERT if self.hw_error else 0)

    def ticks(self, rad: float) -> int:
        return int(round((rad - self.pos_offset) / TWO_PI * self.model.position_per_rev)) + self.get("Homing Offset")

    def rad_from_ticks(self, ticks: int) -> float:
        return (ticks - self.get("Homing Offset")) / self.model.position_per_rev * TWO_PI + self.pos_offset

    # ----- requests (called by the bus with the lock held via the public wrappers) ------
    def touch(self, t: float) -> None:
        """A valid packet for this servo arrived at time t: feeds the bus watchdog."""
        with self.lock:
            self.advance(t)
            self.last_comm = t

    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        """READ: (error, data). Gaps between items read as zero."""
        with self.lock:
            if length < 1 or addr + length > TABLE_EXTENT:
                return P.ERR_ACCESS, b""
            return 0, bytes(self.mem[addr: addr + length])

    def check_write(self, addr: int, data: bytes) -> int:
        """Validate a WRITE without applying it: 0 or a Protocol 2.0 error number."""
        with self.lock:
            items = self.model.items_at(addr, len(data))
            if not items:
                return P.ERR_ACCESS
            for it in items:
                if it.access != "RW":
                    return P.ERR_ACCESS
                if it.eeprom and self.torque_on:
                    return P.ERR_ACCESS
            for it in items:
                if it.addr < addr or it.addr + it.size > addr + len(data):
                    return P.ERR_DATA_LENGTH
            for it in items:
                v = it.decode(data[it.addr - addr: it.addr - addr + it.size])
                e = self._check_value(it, v)
                if e:
                    return e
            return 0

    def _check_value(self, it: T.Item, v: int) -> int:
        if it.name == "Operating Mode" and v not in self.model.modes:
            return P.ERR_DATA_RANGE
        if it.name == "Bus Watchdog" and self.watchdog_tripped and v != 0:
            return P.ERR_DATA_RANGE
        if it.lo is not None and not (it.lo <= v <= it.hi):
            return P.ERR_DATA_RANGE
        if self.watchdog_tripped and it.name.startswith("Goal"):
            return P.ERR_DATA_RANGE  # goals are locked until Bus Watchdog is cleared
        if it.limit is not None:
            if isinstance(it.limit, str):
                lim = self.get(it.limit)
                if abs(v) > lim:
                    return P.ERR_DATA_LIMIT
            elif self.get("Operating Mode") == T.MODE_POSITION:
                lo, hi = self.get(it.limit[0]), self.get(it.limit[1])
                if not lo <= v <= hi:
                    return P.ERR_DATA_LIMIT
            elif not -1_048_575 <= v <= 1_048_575:
                return P.ERR_DATA_RANGE
        return 0

    def write(self, addr: int, data: bytes, t: float | None = None) -> int:
        """WRITE: validate, then apply with side effects. Returns the error number."""
        with self.lock:
            if t is not None:
                self.advance(t)
            e = self.check_write(addr, data)
            if e:
                return e
            for it in self.model.items_at(addr, len(data)):
                raw = data[it.addr - addr: it.addr - addr + it.size]
                self._apply(it, it.decode(raw))
            return 0

    def _apply(self, it: T.Item, v: int) -> None:
        old = self.get(it.name)
        if it.name == "Torque Enable" and v == 1 and self.hw_error & self.get("Shutdown"):
            return  # protective shutdown: only REBOOT re-enables (the write is ignored)
        self.set(it.name, v)
        if it.name == "Operating Mode" and v != old:
            self.set("Profile Acceleration", 0)
            self.set("Profile Velocity", 0)
            if v == T.MODE_POSITION:
                self._rebase_one_turn()
        elif it.name == "Torque Enable" and v == 1 and old == 0:
            # torque on: hold where we are (position modes) and start the profile here
            self.profile.reset(self.theta, 0.0)
            self.vel_int = 0.0
            if self._position_mode():
                self.set("Goal Position", self.ticks(self.theta))
            self._goal_pos_rad = self.theta
        elif it.name == "Goal Position":
            self._goal_pos_rad = self.rad_from_ticks(v)
        elif it.name == "Bus Watchdog":
            self.watchdog_tripped = False
            self.last_comm = self.t

    def _rebase_one_turn(self) -> None:
        turns = math.floor((self.theta - self.pos_offset) / TWO_PI)
        self.pos_offset += turns * TWO_PI

    def reg_write(self, addr: int, data: bytes) -> int:
        with self.lock:
            e = self.check_write(addr, data)
            if e:
                return e
            self.registered = (addr, bytes(data))
            self.set("Registered Instruction", 1)
            return 0

    def action(self, t: float) -> int:
        with self.lock:
            if self.registered is None:
                return P.ERR_INSTRUCTION
            addr, data = self.registered
            self.registered = None
            self.set("Registered Instruction", 0)
            return self.write(addr, data, t)

    def reboot(self, t: float) -> None:
        with self.lock:
            self.advance(t)
            self.t_boot = t
            self._boot_reset()
            self.registered = None

    def check_factory_reset(self, option: int) -> int:
        """0 if FACTORY_RESET with this option (0xFF all, 0x01 keep ID, 0x02 keep ID+baud) may run."""
        with self.lock:
            if option not in (0x01, 0x02, 0xFF):
                return P.ERR_DATA_RANGE
            if self.torque_on:
                return P.ERR_ACCESS
            return 0

    def factory_reset(self, option: int, t: float) -> int:
        with self.lock:
            e = self.check_factory_reset(option)
            if e:
                return e
            self.advance(t)
            self._factory(keep_id=option in (0x01, 0x02), keep_baud=option == 0x02)
            self._boot_reset()
            return 0

    # ----- fault injection for tests ----------------------------------------------------
    def set_load(self, load) -> None:
        """Replace the built-in plant's load callable (tests jam the crank with it)."""
        with self.lock:
            if not hasattr(self.plant, "load"):
                raise TypeError(f"{type(self.plant).__name__} has no load to replace")
            self.plant.load = load

    # ----- physics ----------------------------------------------------------------------
    def _position_mode(self) -> bool:
        return self.get("Operating Mode") in (T.MODE_POSITION, T.MODE_EXTENDED_POSITION, T.MODE_CURRENT_POSITION)

    def advance(self, t: float) -> None:
        """Integrate the servo up to time t (s); no-op if t is not later."""
        with self.lock:
            dt = self.params.dt
            while self.t + dt <= t:
                self._step(dt)
                self.t += dt
            self._update_present()
            if self.history is not None:
                self.history.append((self.t, self.theta))

    def _vel_gains(self) -> tuple[float, float]:
        m, p = self.motor, self.params
        vp0 = self.model.item("Velocity P Gain").default
        vi0 = self.model.item("Velocity I Gain").default
        kp = p.vel_bandwidth * m.Ke * self.get("Velocity P Gain") / vp0
        ki = (m.Ke + p.vel_bandwidth * m.Ke) / p.vel_integral_time * self.get("Velocity I Gain") / vi0
        return kp, ki

    def _step(self, dt: float) -> None:
        m, p, model = self.motor, self.params, self.model
        t_next = self.t + dt
        # bus watchdog
        wd = self.get("Bus Watchdog")
        if 0 < wd <= 127 and not self.watchdog_tripped and t_next - self.last_comm > wd * model.watchdog_unit_s:
            self.watchdog_tripped = True
            self.set("Bus Watchdog", 255)
            self.profile.reset(self.theta, 0.0)
            self._goal_pos_rad = self.theta
        vmax_supply = p.supply_V * self.get("PWM Limit") / model.pwm_max
        mode = self.get("Operating Mode")
        V = 0.0
        if self.torque_on:
            amax = model.rps2_from_accel(self.get("Profile Acceleration")) * TWO_PI
            pv = model.rps_from_velocity(self.get("Profile Velocity")) * TWO_PI
            if mode == T.MODE_VELOCITY:
                goal_w = 0.0 if self.watchdog_tripped else model.rps_from_velocity(self.get("Goal Velocity")) * TWO_PI
                self.profile.track_velocity(goal_w, amax, dt)
                V = self._velocity_loop(self.profile.v, dt, vmax_supply)
            elif self._position_mode():
                vlim = model.rps_from_velocity(self.get("Velocity Limit")) * TWO_PI
                self.profile.track_position(self._goal_pos_rad, pv if pv > 0 else vlim, amax, dt)
                kpp = p.pos_gain * self.get("Position P Gain") / model.item("Position P Gain").default
                w_ref = self.profile.v + kpp * (self.profile.p - self.theta)
                w_ref = max(-vlim, min(vlim, w_ref))
                V = self._velocity_loop(w_ref, dt, vmax_supply)
                if mode == T.MODE_CURRENT_POSITION:
                    V = self._clamp_current(V, abs(self.get("Goal Current")) * model.current_unit_A)
            elif mode == T.MODE_CURRENT:
                i_goal = 0.0 if self.watchdog_tripped else self.get("Goal Current") * model.current_unit_A
                V = max(-vmax_supply, min(vmax_supply, m.R * i_goal + m.Ke * self.w))
            elif mode == T.MODE_PWM:
                pwm = 0 if self.watchdog_tripped else self.get("Goal PWM")
                V = p.supply_V * pwm / model.pwm_max
            if model.current_unit_A is not None and mode != T.MODE_PWM:
                V = self._clamp_current(V, self.get("Current Limit") * model.current_unit_A)
        self._integrate(V, dt, powered=self.torque_on)
        self._protect(dt)

    def _velocity_loop(self, w_ref: float, dt: float, vmax: float) -> float:
        kp, ki = self._vel_gains()
        e = w_ref - self.w
        V = self.motor.Ke * w_ref + kp * e + ki * self.vel_int
        if abs(V) < vmax or V * e < 0:  # conditional integration: no windup at the rail
            self.vel_int += e * dt
        return max(-vmax, min(vmax, V))

    def _clamp_current(self, V: float, i_max: float) -> float:
        m = self.motor
        lo, hi = m.Ke * self.w - m.R * i_max, m.Ke * self.w + m.R * i_max
        return max(lo, min(hi, V))

    def _integrate(self, V: float, dt: float, powered: bool = True) -> None:
        """One plant step under J dw/dt = Kt (V - Ke w)/R - friction (- the plant's load).

        The motor side at the output shaft (drive g V, damping g Ke + viscous, Coulomb
        friction) is handed to the plant at the crank. Unpowered (torque off) the H-bridge
        is open: no current, no electrical braking.
        """
        m, fr, s = self.motor, self.params.friction, self._s
        g = m.Kt / m.R if powered else 0.0
        if not powered:
            V = m.Ke * self.w  # terminal voltage = back-EMF, I = 0
        self.plant.step(dt, s * (g * V), s * s * (g * m.Ke + fr.viscous_Nms), abs(s) * fr.coulomb_Nm)
        self.V = V
        self.I = m.current(V, self.w)
        self.tau = m.Kt * self.I

    def _protect(self, dt: float) -> None:
        p = self.params
        p.thermal.step(dt, self.I**2 * self.motor.R)
        err = self.hw_error
        if self.torque_on and self.overload.step(dt, self.tau):
            err |= HW_OVERLOAD
        if p.thermal.T > self.get("Temperature Limit"):
            err |= HW_OVERHEAT
        v10 = p.supply_V * 10
        if not self.get("Min Voltage Limit") <= v10 <= self.get("Max Voltage Limit"):
            err |= HW_VOLTAGE
        if self.encoder_fault:
            err |= HW_ENCODER
        self.hw_error = err
        if err & self.get("Shutdown") and self.torque_on:
            self.set("Torque Enable", 0)

    def _update_present(self) -> None:
        model = self.model
        self.set("Hardware Error Status", self.hw_error)
        self.set("Present Position", self.ticks(self.theta))
        self.set("Present Velocity", int(round(self.w / TWO_PI * 60.0 / model.velocity_unit_rpm)))
        if model.current_unit_A is not None:
            self.set("Present Current", int(round(self.I / model.current_unit_A)))
        else:
            stall = self.motor.stall_torque(self.params.supply_V)
            self.set("Present Load", int(round(1000.0 * self.tau / stall)))
        self.set("Present PWM", int(round(self.V / self.params.supply_V * model.pwm_max)))
        self.set("Present Input Voltage", int(round(self.params.supply_V * 10)))
        self.set("Present Temperature", int(round(self.params.thermal.T)))
        self.set("Velocity Trajectory", int(round(self.profile.v / TWO_PI * 60.0 / model.velocity_unit_rpm)))
        self.set("Position Trajectory", self.ticks(self.profile.p))
        self.set("Realtime Tick", int((self.t - self.t_boot) * 1000) % 32768)
        moving = abs(self.get("Present Velocity")) > self.get("Moving Threshold")
        self.set("Moving", int(moving))
        status = 0
        if self._position_mode() and abs(self.ticks(self._goal_pos_rad) - self.ticks(self.theta)) <= 20 \
                and not self.profile.active:
            status |= 0x01  # in position
        if self.profile.active:
            status |= 0x02
        status |= (self.profile.kind & 3) << 4
        self.set("Moving Status", status)
