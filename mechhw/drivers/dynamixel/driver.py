"""Dynamixel X-series crank driver over dynamixel-sdk (Protocol 2.0).

The servo runs in velocity mode (Operating Mode 1) so the crank can turn forever; the
host unwraps Present Position (4096 ticks per output rev, a 32-bit counter that
restarts within one turn at power-up/REBOOT) into a continuous crank phase.

Per telemetry tick, one cycle is: one GroupSyncRead of Present Current/Load, Velocity
and Position (addresses 126-135, 10 bytes) then one GroupSyncWrite of Goal Velocity
(no status packet). Every ``slow_every`` ticks a READ of 70-146 adds hardware error,
bus watchdog, input voltage and temperature.

Phase tracking (``_command``): crank velocity command
``v = v_ff + a_ff * lead + Kp * (phase_cmd - phase_meas)`` with ``Kp = phase_gain``
(default 15 1/s: a phase error decays with a 67 ms time constant), ``a_ff`` the
schedule's acceleration and ``lead`` = half a tick + 10 ms of servo velocity-loop lag
(option ``lead_ms``), clamped to ``max_rpm``; the servo's own velocity loop and Profile
Acceleration (from ``max_accel``) do the rest.

Options: the ``[options]`` table, parsed once into ``options.DynamixelOptions`` (the
defaults and units are there). The port goes through ``drivers.transport``: a device
path, a pty, a pyserial URL (``socket://host:port``), or ``"sim"`` for the bundled
simulator in-process (``sim.dxl_server.DxlDirectLink``: the SDK's bytes answered in the
driver's own thread), which turns the crank plant handed in at open (``plant=``). Every
wait, timeout and time stamp is on the driver's ``clock``; with ``port = "sim"`` it may be
a ``base.VirtualClock``, so driver and simulator run in simulated time.
"""

from __future__ import annotations

import math
from typing import Any

from mechhw.drivers import transport
from mechhw.drivers.base import CrankDriver, DeviceConfig, Telemetry
from mechhw.drivers.dynamixel import table as T
from mechhw.drivers.dynamixel.options import DynamixelOptions, parse_options
from mechhw.drivers.dynamixel.port import PORT_ERRORS, make_port_handler, usb_latency_ms
from mechhw.drivers.dynamixel.protocol import ERROR_NAMES, PositionUnwrapper, signed16, signed32
from mechhw.errors import DeviceError, DeviceFault, DeviceTimeout, InputError, PortLost, require

BLOCK_ADDR = 126  # Present Current/Load (2) + Present Velocity (4) + Present Position (4)
BLOCK_LEN = 10
SLOW_ADDR = 70  # Hardware Error Status ... Present Temperature (146)
SLOW_LEN = 77


class DynamixelDriver(CrankDriver):
    """Crank driven by one Dynamixel X-series servo in velocity mode."""

    #: sample_lag_s: sampling instant minus the tick's start (s); large when a read was retried
    extra_columns = ("current_A", "voltage_V", "temperature_C", "hw_error", "velocity_cmd_rps", "sample_lag_s")

    parse_options = staticmethod(parse_options)

    def __init__(self, config: DeviceConfig, *, plant=None, clock=None):
        """``plant``: what the simulated servo turns (``port = "sim"`` only): a
        ``sim.plant.CrankPlant`` or a ``load(phase_rev, speed_rps)`` callable, N m at the crank.
        ``clock``: the time of every wait, timeout and time stamp (``base.WallClock`` by
        default); a ``base.VirtualClock`` (``port = "sim"`` only) runs driver and simulator
        in simulated time."""
        o: DynamixelOptions = parse_options(config.options, config.source)
        sim = transport.is_sim(config.port)
        if clock is not None and hasattr(clock, "listen") and not sim:
            raise InputError(config.source, "port", 'a simulated clock needs port = "sim"')
        for key in ("load", "sim_overload_s"):
            if getattr(o, key) is not None and not sim:
                raise InputError(config.source, f"options.{key}", 'only meaningful with port = "sim"')
        if plant is not None and not sim:
            raise InputError(config.source, "port", 'a simulated crank load needs port = "sim"')
        self.options = o
        self._plant = plant
        self.dxl_id: int = o.id
        self.model: T.Model = T.model_by_name(o.model)
        self.torque_constant = o.torque_constant
        self.torque_offset = o.torque_offset
        self.phase_gain = o.phase_gain
        self.lead_s = o.lead_s(config.telemetry_hz)
        self._ff_prev: tuple[float, float] | None = None
        self.watchdog_ms = o.watchdog_ms
        self.retries = o.retries
        self.slow_every = max(1, o.slow_every)
        # the bundled simulator answers from a thread of this very process: it competes for
        # the CPU (and the GIL) with the caller, so its replies get a wider margin
        self._margin_s = o.margin_s(sim)
        self._latency_opt = o.usb_latency_ms
        self.sim = None  # the in-process simulator when port == "sim"
        self.port = None
        self.packet = None
        self._sdk = None
        self._unwrap = PositionUnwrapper(self.model.position_per_rev)
        self._state: dict[str, Any] = {}
        self._fresh = False
        self._slow: dict[str, Any] = {}
        self._cycle = 0
        self._v_cmd = 0.0
        self._watchdog_on = False
        self._shutdown = 0x34  # Shutdown item default: overheat, electrical shock, overload
        super().__init__(config, clock)

    # ----- helpers: units ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.config.name

    def _crank_phase(self, ticks: int) -> float:
        return self.config.motor_to_crank(ticks / self.model.position_per_rev)

    def _crank_rps(self, raw_vel: int) -> float:
        return self.config.direction * self.model.rps_from_velocity(raw_vel) / self.config.ratio

    def _raw_velocity(self, crank_rps: float) -> int:
        motor_rps = crank_rps * self.config.ratio * self.config.direction
        raw = self.model.velocity_from_rps(motor_rps)
        lim = self._vel_limit_raw
        return max(-lim, min(lim, raw))

    def _torque_motor(self, raw_cur: int) -> tuple[float | None, float | None]:
        """(motor torque N m, current A) from item 126 (current, or load in 0.1 % on XL)."""
        if self.model.current_unit_A is not None:
            i = raw_cur * self.model.current_unit_A
            return self.torque_constant * i + self.torque_offset, i
        return raw_cur / 1000.0 * self.model.spec.stall_torque_Nm, None

    # ----- helpers: bus ---------------------------------------------------------------------
    def _check(self, what: str, result: int, error: int = 0, *, alert_ok: bool = False) -> None:
        sdk = self._sdk
        if result == sdk.COMM_SUCCESS:
            code = error & 0x7F
            if code:
                raise DeviceError(self.name, f"{what}: servo replied {ERROR_NAMES.get(code, f'error {code}')}")
            if error & 0x80 and not alert_ok:
                self._raise_hw_error(what)
            return
        if result == sdk.COMM_RX_TIMEOUT:
            raise DeviceTimeout(self.name, f"{what}: no reply from ID {self.dxl_id} within {self._timeout_ms():.1f} ms "
                                           f"on {self.port.port_name} at {self.config.baud} baud")
        if result == sdk.COMM_TX_FAIL:
            raise PortLost(self.name, f"{what}: could not write to {self.port.port_name}")
        raise DeviceError(self.name, f"{what}: {self.packet.getTxRxResult(result).strip('[]')}")

    def _timeout_ms(self) -> float:
        return 1000.0 * (30 * 10.0 / self.config.baud + 2 * self._latency_s + self._margin_s)

    def _io(self, what: str, fn, *, retry: bool = True, alert_ok: bool = False):
        """Run one transaction ``fn() -> (value, comm_result, status_error)``.

        Idempotent transactions (reads, absolute writes) are retried on timeout or a
        corrupt reply; serial failures become PortLost.
        """
        sdk = self._sdk
        attempts = 1 + (self.retries if retry else 0)
        for k in range(attempts):
            try:
                value, result, error = fn()
            except PORT_ERRORS as e:  # the adapter was unplugged or the pty closed
                raise PortLost(self.name, f"{what}: port {self.port.port_name} lost: {e}") from e
            if result in (sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT) and k + 1 < attempts:
                self.retry_count += 1
                self.clock.sleep(self._timeout_ms() * self.port.timeout_scale / 1000.0)  # let a late reply drain
                self._clear_port()
                self.port.timeout_scale *= 2.0  # a busy host: give the next attempt longer
                continue
            self.port.timeout_scale = 1.0
            self._check(what, result, error, alert_ok=alert_ok)
            return value
        raise AssertionError("unreachable")

    def _clear_port(self) -> None:
        try:
            self.port.clearPort()
        except PORT_ERRORS as e:
            raise PortLost(self.name, f"port {self.port.port_name} lost: {e}") from e

    def _read_bytes(self, what: str, addr: int, length: int, retry: bool = True) -> bytes:
        """READ with a length check: a late reply to an earlier request counts as corrupt."""

        def txrx():
            result = self.packet.readTx(self.port, self.dxl_id, addr, length)
            if result != self._sdk.COMM_SUCCESS:
                return b"", result, 0
            return self._rx_status(self.dxl_id, length)

        return self._io(what, txrx, retry=retry, alert_ok=True)

    def _rx_status(self, dxl_id: int, length: int) -> tuple[bytes, int, int]:
        """Receive the status packet of ``dxl_id`` carrying exactly ``length`` data bytes.

        A status with another ID or length is a late reply to an earlier request (after a
        timeout and retry): it is skipped, and waiting goes on until the port's timeout.
        The SDK's own readRx would slice a longer packet to ``length`` and return it.
        """
        sdk = self._sdk
        while True:
            pkt, result = self.packet.rxPacket(self.port, False)
            if result != sdk.COMM_SUCCESS:
                return b"", result, 0
            n = pkt[5] | (pkt[6] << 8)
            if pkt[4] == dxl_id and n == length + 4:
                return bytes(pkt[9: 9 + length]), result, pkt[8]
            self.stale_replies += 1
            if self.port.isPacketTimeout():
                return b"", sdk.COMM_RX_TIMEOUT, 0

    def _read(self, item: str, retry: bool = True) -> int:
        it = self.model.item(item)
        return it.decode(self._read_bytes(f"read {item}", it.addr, it.size, retry))

    def _write(self, item: str, value: int, retry: bool = True) -> None:
        """Write an absolute value (idempotent, so retried on timeout)."""
        it = self.model.item(item)
        fn = {1: self.packet.write1ByteTxRx, 2: self.packet.write2ByteTxRx, 4: self.packet.write4ByteTxRx}[it.size]
        raw = value & ((1 << 8 * it.size) - 1)

        def tx():
            result, error = fn(self.port, self.dxl_id, it.addr, raw)
            return None, result, error

        self._io(f"write {item}={value}", tx, retry=retry, alert_ok=True)

    # ----- lifecycle hooks -------------------------------------------------------------------
    def _open(self) -> None:
        sdk = self._sdk = require("dynamixel_sdk", "hw")
        self.retry_count = 0
        self.stale_replies = 0
        cfg = self.config
        port_name = cfg.port
        if transport.is_sim(cfg.port):
            self.sim = self._start_sim()
            port_name = self.sim.port
            self._latency_s = 0.0
        else:
            lat = self._latency_opt if self._latency_opt is not None else usb_latency_ms(cfg.port)
            self._latency_s = (16.0 if lat is None and "ttyUSB" in cfg.port else (lat or 0.0)) / 1000.0
        self.port = make_port_handler(sdk, port_name, cfg.baud, self._latency_s, self._margin_s, self.name, cfg.source,
                                      clock=self.clock, link=self.sim)
        self.packet = sdk.PacketHandler(2.0)
        try:
            ok = self.port.openPort()
        except PortLost:
            self._stop_sim()
            raise
        except Exception as e:
            self._stop_sim()
            raise PortLost(self.name, f"cannot open {port_name}: {e}") from e
        if not ok:
            self._stop_sim()
            raise DeviceError(self.name, f"cannot open {port_name} at {cfg.baud} baud (dynamixel-sdk refuses this rate)")
        try:
            self._setup()
        except BaseException:
            self._close()
            raise

    def _start_sim(self):
        from mechhw.drivers.sim.dxl_server import direct_sim
        from mechhw.drivers.sim.servo import ServoParams

        o = self.options
        plant = self._plant
        if plant is None and o.load is not None:
            raise InputError(self.config.source, "options.load",
                             "a load file is read by `mechhw drive` / `mechhw bench`; a script passes the load "
                             "itself: open_driver(config, plant=load)")
        params = ServoParams()
        sim = self.config.sim
        if "coulomb_friction_Nm" in sim or "viscous_friction_Nm_s" in sim:
            from mechhw.drivers.sim.motor import Friction

            params.friction = Friction(sim.get("coulomb_friction_Nm", params.friction.coulomb_Nm),
                                       sim.get("viscous_friction_Nm_s", params.friction.viscous_Nms))
        params.zero_offset_rad = math.radians(sim.get("zero_offset_deg", 0.0))
        params.torque_constant_Nm_per_A = sim.get("torque_constant_Nm_per_A")
        if o.sim_overload_s is not None:
            params.overload_time_s = o.sim_overload_s
        return direct_sim(self.model.name, ids=(self.dxl_id,), baud=self.config.baud, load=plant, clock=self.clock,
                          ratio=self.config.ratio, direction=self.config.direction, params=params)

    def _setup(self) -> None:
        sdk = self._sdk
        try:
            number = self._io("ping", lambda: self.packet.ping(self.port, self.dxl_id), alert_ok=True)
        except DeviceTimeout:
            raise DeviceTimeout(self.name, f"no Dynamixel with ID {self.dxl_id} answers on {self.port.port_name} at "
                                           f"{self.config.baud} baud: check the 12 V supply, the cable, and the servo's "
                                           "ID and Baud Rate (DYNAMIXEL Wizard)") from None
        if number != self.model.number:
            found = T.MODELS_BY_NUMBER.get(number)
            raise DeviceError(self.name, f"ID {self.dxl_id} is model {number} ({found.name if found else 'unknown'}), "
                                         f"the device file says {self.model.name} ({self.model.number})")
        self._write("Torque Enable", 0)
        if self._read("Return Delay Time") != 0:
            self._write("Return Delay Time", 0)  # EEPROM: needs torque off (done above)
        if self._read("Operating Mode") != T.MODE_VELOCITY:
            self._write("Operating Mode", T.MODE_VELOCITY)
        if self._read("Bus Watchdog") != 0:
            self._write("Bus Watchdog", 0)
        self._vel_limit_raw = self._read("Velocity Limit")
        motor_rps_max = self.config.max_rpm / 60.0 * self.config.ratio
        limit_rps = self.model.rps_from_velocity(self._vel_limit_raw)
        if motor_rps_max > limit_rps * 1.0001:
            raise InputError(self.config.source, "max_rpm",
                             f"{self.config.max_rpm} crank rpm needs {motor_rps_max * 60:.1f} servo rpm; the servo's "
                             f"Velocity Limit is {limit_rps * 60:.1f} rpm ({self._vel_limit_raw} x 0.229 rpm)")
        accel = self.model.accel_from_rps2(self.config.max_accel * self.config.ratio)
        self._write("Profile Acceleration", max(1, min(32767, accel)))
        self._sync_read = self._make_sync_read()
        self._sync_write = sdk.GroupSyncWrite(self.port, self.packet, self.model.item("Goal Velocity").addr, 4)
        self._hw_error = self._read("Hardware Error Status")
        self._shutdown = self._read("Shutdown")
        raw = self._read("Present Position")
        self._unwrap = PositionUnwrapper(self.model.position_per_rev)
        self._unwrap.update(raw)
        self._read_slow()

    def _make_sync_read(self):
        sdk = self._sdk
        driver = self

        class ErrorKeepingSyncRead(sdk.GroupSyncRead):
            """GroupSyncRead that keeps each status packet's error byte (the SDK drops it)."""

            def rxPacket(self):
                self.last_result = False
                self.errors = {}
                result = sdk.COMM_RX_FAIL
                for dxl_id in self.data_dict:
                    data, result, err = driver._rx_status(dxl_id, self.data_length)
                    self.data_dict[dxl_id] = list(data)
                    self.errors[dxl_id] = err
                    if result != sdk.COMM_SUCCESS:
                        return result
                self.last_result = True
                return result

        g = ErrorKeepingSyncRead(self.port, self.packet, BLOCK_ADDR, BLOCK_LEN)
        g.addParam(self.dxl_id)
        return g

    def _close(self) -> None:
        try:
            if self.port is not None and self.port.is_open:
                self.port.closePort()
        except Exception:
            pass
        self._stop_sim()

    def _stop_sim(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None

    # ----- telemetry ---------------------------------------------------------------------------
    def _read_block(self) -> dict:
        """One sync read of 126-135; updates the unwrapped position. Retried on timeouts."""
        g = self._sync_read

        def txrx():
            self._t_req = self.clock.now()  # the servo samples when the request arrives
            return None, g.txRxPacket(), 0

        self._io("sync read 126-135", txrx)
        alert = bool(g.errors.get(self.dxl_id, 0) & 0x80)
        if alert and not self._hw_error:
            self._hw_error = self._read("Hardware Error Status")  # explain it in the telemetry
        elif not alert:
            self._hw_error = 0
        cur = signed16(g.getData(self.dxl_id, 126, 2))
        vel = signed32(g.getData(self.dxl_id, 128, 4))
        pos = g.getData(self.dxl_id, 132, 4)
        ticks = self._unwrap.update(pos)
        t = self._t_req + 15 * 10.0 / self.config.baud  # + wire time of the 15-byte request
        self._state = {"t": t, "cur": cur, "vel": vel, "ticks": ticks, "alert": alert}
        return self._state

    def _read_slow(self) -> dict:
        data = self._read_bytes("read 70-146", SLOW_ADDR, SLOW_LEN)

        def get(item):
            it = self.model.item(item)
            return it.decode(data[it.addr - SLOW_ADDR: it.addr - SLOW_ADDR + it.size])

        self._slow = {
            "hw_error": get("Hardware Error Status"),
            "torque": get("Torque Enable"),
            "watchdog": get("Bus Watchdog"),
            "voltage_V": get("Present Input Voltage") * self.model.voltage_unit_V,
            "temperature_C": float(get("Present Temperature")),
        }
        self._hw_error = self._slow["hw_error"]
        return self._slow

    def _raise_hw_error(self, what: str) -> None:
        bits = self._read("Hardware Error Status")
        self._hw_error = bits
        words = "; ".join(T.explain_hw_error(bits)) or "alert bit set but Hardware Error Status reads 0"
        if bits & self._shutdown:
            after = "the servo removed torque and keeps it off until reboot()"
        else:
            after = "not a shutdown cause (Shutdown item), run stopped for safety"
        raise DeviceFault(self.name, f"{what}: hardware error 0x{bits:02x} ({words}); {after}")

    def _check_slow(self) -> None:
        s = self._read_slow()
        if s["hw_error"]:
            self._raise_hw_error("status check")
        if self._watchdog_on and s["watchdog"] == 255:
            raise DeviceTimeout(self.name, "the servo's bus watchdog tripped (host silent too long): motor stopped")

    def _sample(self, st: dict) -> Telemetry:
        tq, cur = self._torque_motor(st["cur"])
        hw = self._hw_error
        errors = tuple(T.explain_hw_error(hw))
        return Telemetry(
            time_s=st["t"],
            phase=self._crank_phase(st["ticks"]),
            velocity_rps=self._crank_rps(st["vel"]),
            torque_Nm=None if tq is None else self.config.crank_torque(tq),
            current_A=cur,
            voltage_V=self._slow.get("voltage_V"),
            temperature_C=self._slow.get("temperature_C"),
            errors=errors,
            extra={"current_A": cur, "voltage_V": self._slow.get("voltage_V"),
                   "temperature_C": self._slow.get("temperature_C"), "hw_error": hw,
                   "velocity_cmd_rps": self._v_cmd, "sample_lag_s": st.get("lag", 0.0)},
        )

    def _poll(self) -> Telemetry:
        st = self._state if self._fresh else self._read_block()
        self._fresh = False  # consumed: the next poll reads again unless _command reads first
        return self._sample(st)

    # ----- motion hooks ------------------------------------------------------------------------------
    def _set_velocity(self, crank_rps: float) -> None:
        raw = self._raw_velocity(crank_rps)
        self._v_cmd = crank_rps
        w = self._sync_write
        w.clearParam()
        w.addParam(self.dxl_id, list(int(raw & 0xFFFFFFFF).to_bytes(4, "little")))

        self._io("sync write Goal Velocity", lambda: (None, w.txPacket(), 0), retry=False)

    def _watchdog(self, on: bool) -> None:
        if on and self.watchdog_ms > 0:
            self._write("Bus Watchdog", 0)  # clears a tripped watchdog as well
            self._write("Bus Watchdog", max(1, min(127, int(round(self.watchdog_ms / 20.0)))))
            self._watchdog_on = True
        elif self._watchdog_on:
            self._watchdog_on = False
            self._write("Bus Watchdog", 0)

    def _enable(self) -> None:
        hw = self._read("Hardware Error Status")
        if hw:
            self._hw_error = hw
            raise DeviceFault(self.name, f"cannot enable: hardware error 0x{hw:02x} ("
                              + "; ".join(T.explain_hw_error(hw)) + "); call reboot() after fixing the cause")
        self._write("Goal Velocity", 0)
        self._write("Torque Enable", 1)
        if self._read("Torque Enable") != 1:
            raise DeviceFault(self.name, "the servo refused Torque Enable")

    def _disable(self) -> None:
        self._write("Torque Enable", 0, retry=False)
        self._watchdog(False)

    def _emergency_stop(self) -> None:
        self._write("Torque Enable", 0, retry=False)

    def _stop(self) -> None:
        deadline = self.clock.now() + 1.0 + abs(self._v_cmd) / max(self.config.max_accel, 1e-3)
        self._set_velocity(0.0)
        while self.clock.now() < deadline:
            st = self._read_block()
            if abs(st["vel"]) <= 1:
                break
            self.clock.sleep(0.005)
        self._watchdog(False)

    def _command(self, phase: float, velocity_rps: float) -> None:
        """Velocity command = feed-forward (+ acceleration lead) + phase_gain * phase error.

        The schedule's acceleration, estimated from successive feed-forward velocities, is
        led by ``lead_s`` (half a tick of zero-order hold + the servo's velocity-loop lag,
        ~10 ms) so ramps are followed without a steady lag; the result is clamped to max_rpm.
        """
        t_tick = self.clock.now()
        st = self._read_block()
        self._fresh = True  # the poll that follows in the same tick reuses this read
        if st["alert"]:
            self._raise_hw_error("during motion")
        self._cycle += 1
        if self._cycle % self.slow_every == 0:
            self._check_slow()
        accel = 0.0
        if self._ff_prev is not None:
            dt = t_tick - self._ff_prev[0]
            if 0 < dt < 0.1:
                accel = (velocity_rps - self._ff_prev[1]) / dt
        self._ff_prev = (t_tick, velocity_rps)
        # compare with where the schedule is at the sampling instant (a retried read is late)
        st["lag"] = st["t"] - t_tick
        err = phase + velocity_rps * st["lag"] - self._crank_phase(st["ticks"])
        vmax = self.config.max_rpm / 60.0
        v = velocity_rps + accel * self.lead_s + self.phase_gain * err
        self._set_velocity(max(-vmax, min(vmax, v)))

    def _run_schedule(self, schedule, record) -> None:
        self._ff_prev = None
        self._check_slow()
        if self._slow["torque"] != 1:
            self._enable()
        self._watchdog(True)
        try:
            super()._run_schedule(schedule, record)
        finally:
            if self._watchdog_on:
                try:
                    self._watchdog(False)
                except DeviceError:
                    pass

    def _move_to(self, phase: float, velocity_rps: float) -> None:
        """Velocity-mode approach: v = min(vmax, sqrt(2 a d), Kp d) toward the target, then 0."""
        if self._read("Torque Enable") != 1:
            self._enable()
        self._watchdog(True)
        vmax = min(abs(velocity_rps), self.config.max_rpm / 60.0)
        a = self.config.max_accel
        tol = 0.5 / 360.0
        st = self._read_block()
        dist0 = abs(phase - self._crank_phase(st["ticks"]))
        deadline = self.clock.now() + 3.0 + 2.0 * dist0 / max(vmax, 1e-3) + vmax / max(a, 1e-3)
        settled = 0
        try:
            while True:
                st = self._read_block()
                if st["alert"]:
                    self._raise_hw_error("move")
                err = phase - self._crank_phase(st["ticks"])
                if abs(err) < tol and abs(self._crank_rps(st["vel"])) < 0.01:
                    settled += 1
                    if settled >= 3:
                        break
                else:
                    settled = 0
                v = min(vmax, math.sqrt(2 * a * abs(err)) * 0.8, 4.0 * abs(err))
                self._set_velocity(math.copysign(v, err))
                if self.clock.now() > deadline:
                    raise DeviceTimeout(self.name, f"move to phase {phase:.4f} did not settle "
                                                   f"(error {err * 360:.2f} deg)")
                self.clock.sleep(0.005)
        finally:
            try:
                self._set_velocity(0.0)
            finally:
                self._watchdog(False)

    def _home(self) -> None:
        """Go to the nearest whole crank turn and call it phase 0.

        Crank zero is the servo's absolute single-turn position plus ``zero_offset`` (the
        servo's encoder is absolute within one output turn; with ``ratio != 1`` this
        assumes the crank was not turned by hand while the servo was unpowered).
        """
        st = self._read_block()
        target = round(self._crank_phase(st["ticks"]))
        self._move_to(float(target), self.config.max_rpm / 60.0)
        turns_motor = target * self.config.ratio * self.config.direction
        self._unwrap.total -= int(round(turns_motor * self.model.position_per_rev))

    # ----- extra public API ----------------------------------------------------------------------------
    def reboot(self) -> None:
        """REBOOT the servo (clears a protective shutdown); position stays continuous."""
        self._call(self._reboot)

    def _reboot(self) -> None:
        try:
            self._io("reboot", lambda: (None, *self.packet.reboot(self.port, self.dxl_id)), retry=False, alert_ok=True)
        except DeviceTimeout:
            pass  # the status reply may be lost while it restarts: the pings below tell
        deadline = self.clock.now() + 1.0
        while True:  # the servo is deaf while it restarts
            self.clock.sleep(0.01)
            n, result, _ = self.packet.ping(self.port, self.dxl_id)
            if result == self._sdk.COMM_SUCCESS:
                break
            if self.clock.now() > deadline:
                raise DeviceTimeout(self.name, "servo did not come back after REBOOT")
        self._watchdog_on = False
        self._write("Operating Mode", T.MODE_VELOCITY)
        accel = self.model.accel_from_rps2(self.config.max_accel * self.config.ratio)
        self._write("Profile Acceleration", max(1, min(32767, accel)))
        self._unwrap.rebase(self._read("Present Position"))
        self._read_slow()

    def hardware_error(self) -> list[str]:
        """Hardware Error Status read now, explained in words (empty when healthy)."""
        return self._call(lambda: T.explain_hw_error(self._read("Hardware Error Status")))
