"""Host side of the mechhw stepper controller (firmware in mechhw/firmware/): the CrankDriver.

Units: crank revolutions and seconds at the CrankDriver API; microsteps and MCU
ticks (``protocol.TICK_HZ``) on the wire. The conversion uses the device config:
``motor_rev = config.crank_to_motor(crank_rev)`` and ``microsteps = motor_rev * U``
with ``U = steps_per_rev * microsteps`` (the options).

``_run_schedule`` queues the whole motion ahead of time (``steps``: step times, then
segments), keeps the firmware queue fed and records telemetry timed by the controller's
clock (``clock.ClockSync``); every exchange goes through ``link.Link``.
"""

from __future__ import annotations

import math
import random
import threading
import time
from typing import Callable

import numpy as np

from mechhw.drivers import transport
from mechhw.drivers.base import CrankDriver, DeviceConfig, Telemetry
from mechhw.drivers.stepper.clock import ClockSync
from mechhw.drivers.stepper.link import Link
from mechhw.drivers.stepper.options import StepperOptions, parse_options
from mechhw.drivers.stepper.steps import Segment, compress, step_times
from mechhw.errors import DeviceError, DeviceFault, DeviceTimeout
from mechhw.firmware import protocol as P

#: move_profile(distance_rev, v_max_rps, accel_rps2) -> (t (n,) s, x (n,) rev), x from 0 to distance
MoveProfile = Callable[[float, float, float], tuple[np.ndarray, np.ndarray]]


class StepperDriver(CrankDriver):
    """CrankDriver for the mechhw stepper controller (STEP/DIR driver on an ATmega328P).

    ``config.options`` are parsed into ``options.StepperOptions``. ``transport``: any
    object with pyserial's ``read``, ``write``, ``in_waiting``, ``reset_input_buffer``,
    ``close`` (otherwise ``config.port`` is opened by ``drivers.transport``; ``"sim"``
    starts the simavr harness running the real firmware). ``move_profile(distance_rev,
    v_max_rps, accel_rps2) -> (t (n,) s, x (n,) rev)``: the rest-to-rest move that
    ``move_to`` (and homing with a zero offset) plays, from 0 to ``distance``; mechhw.jobs
    passes the design's (``design.schedule``). Without one, ``move_to`` is refused.
    """

    extra_columns = ("position_steps", "queue", "missed", "underruns", "retransmits", "flags")

    parse_options = staticmethod(parse_options)

    def __init__(self, config: DeviceConfig, transport=None, *, move_profile: MoveProfile | None = None,
                 plant=None):
        """``plant`` (``port = "sim"``): the MuJoCo crank the simulated motor turns, a
        ``sim.stepper_sim.CrankModel`` (None: an ideal crank that follows every step)."""
        o: StepperOptions = parse_options(config.options, config.source)
        self.options = o
        self._plant = plant
        self.move_profile = move_profile
        self.steps_per_motor_rev = o.steps_per_motor_rev
        self.use_index = o.index
        self.watchdog_ms = o.watchdog_ms
        self.keepalive_s = o.keepalive_s
        self.tolerance_ticks = int(o.tolerance_us * P.TICK_HZ / 1e6)
        self.lead_s = o.lead_s
        self._transport = transport
        self._owns_port = transport is None
        self.sim = None
        self.link: Link | None = None
        self.sync = ClockSync()
        self.identity: P.Identify | None = None
        self._last_status: P.Status | None = None
        self._last_poll: tuple[float, int] | None = None  # (mcu ticks unwrapped, position)
        self._counters0 = (0, 0)
        self._keepalive_stop = threading.Event()
        self._keepalive_thread: threading.Thread | None = None
        super().__init__(config)
        if self.keepalive_s > 0:
            self._keepalive_thread = threading.Thread(target=self._keepalive_loop, daemon=True,
                                                      name=f"mechhw-keepalive-{config.name}")
            self._keepalive_thread.start()

    # ----- units --------------------------------------------------------------------------
    def crank_to_steps(self, crank_rev):
        """Crank revolutions -> firmware position in microsteps (float or array)."""
        return (np.asarray(crank_rev) + self.config.zero_offset) * self.config.ratio * self.config.direction \
            * self.steps_per_motor_rev

    def steps_to_crank(self, steps):
        """Firmware position (microsteps) -> crank revolutions."""
        return self.config.direction * (np.asarray(steps, dtype=np.float64) / self.steps_per_motor_rev) \
            / self.config.ratio - self.config.zero_offset

    # ----- lifecycle hooks ------------------------------------------------------------------
    def _open(self) -> None:
        name = self.config.name
        o = self.options
        if self._transport is None:
            port = self.config.port
            if transport.is_sim(port):
                from mechhw.drivers.sim.stepper_sim import sim_for_config

                self.sim = sim_for_config(self.config, o, self._plant).start()
                port = self.sim.port
            try:
                self._transport = transport.open_port(port, self.config.baud, timeout=0.002, device=name,
                                                      source=self.config.source)
            except BaseException:
                self._stop_sim()
                raise
        rt = o.reply_timeout_ms
        self.link = Link(self._transport, name, self.config.baud,
                         reply_timeout=None if rt is None else rt / 1000.0, retries=o.retries)
        try:
            try:
                self._transport.reset_input_buffer()
            except Exception:
                pass
            # a real Uno resets when the port opens (DTR) and its bootloader listens for
            # up to ~1 s before the firmware runs: keep asking for open_timeout_s
            deadline = time.monotonic() + o.open_timeout_s
            while True:
                try:
                    self._identify()
                    break
                except DeviceTimeout:
                    if time.monotonic() > deadline:
                        raise
            session = random.randrange(1, 256)
            self.link.transact(P.req_connect(session), check_session=False)
            self.link.session = session
            self.link.transact(P.req_set_watchdog(self.watchdog_ms))
            self.link.transact(P.req_enable(False))
            for _ in range(4):
                self._status()
            st = self._last_status
            self._counters0 = (st.missed, st.underruns)
        except BaseException:
            self._close()
            raise

    def _identify(self) -> P.Identify:
        _, data = self.link.transact(P.req_identify(), check_session=False)
        try:
            ident = P.parse_identify(data)
        except Exception as e:
            raise DeviceFault(self.config.name, f"bad IDENTIFY reply {data.hex()}") from e
        if ident.proto != P.VERSION:
            raise DeviceFault(self.config.name, f"firmware speaks protocol {ident.proto}, this host {P.VERSION}: "
                                                "reflash mechhw/firmware")
        if ident.tick_hz != P.TICK_HZ:
            raise DeviceFault(self.config.name, f"firmware clock {ident.tick_hz} Hz, expected {P.TICK_HZ}")
        self.identity = ident
        return ident

    def _close(self) -> None:
        self._keepalive_stop.set()
        if self._transport is not None and self._owns_port:
            try:
                self._transport.close()
            except Exception:
                pass
        self._stop_sim()

    def _stop_sim(self) -> None:
        if self.sim is not None:
            try:
                self.sim.stop()
            except Exception:
                pass

    def close(self) -> None:
        self._keepalive_stop.set()
        super().close()

    # ----- keepalive ------------------------------------------------------------------------
    def _keepalive_loop(self) -> None:
        while not self._keepalive_stop.wait(self.keepalive_s):
            if self._closed:
                return
            try:
                self._call(self._ping)
            except Exception:
                pass  # the next real call reports the fault

    def _ping(self) -> None:
        if self.link is not None and not self._closed:
            self._status()

    # ----- primitives -----------------------------------------------------------------------
    def _status(self) -> P.Status:
        t0 = time.monotonic()
        _, data = self.link.transact(P.req_status())
        t1 = time.monotonic()
        st = P.parse_status(data)
        tm = 0.5 * (t0 + t1)
        chk = self.sync.check(tm, st.clock, slack_s=t1 - t0)
        if chk.kind == "backwards":
            raise DeviceFault(self.config.name, f"controller clock went back by {-chk.since_last_s * 1000:.1f} ms: "
                                                "it was reset or is not the device it was")
        if chk.kind == "ahead":
            raise DeviceFault(self.config.name, f"controller clock jumped ahead by {chk.miss_s * 1000:.1f} ms: "
                                                "it was reset or is not the device it was")
        if chk.kind == "behind":
            # the clock ran on but fell behind the prediction (a starved simulator, a stalled
            # host): the old fit no longer maps host time to it, start it again from here
            self.sync.reanchor(tm, st.clock)
        else:
            self.sync.add(tm, st.clock)
        self._last_status = st
        return st

    def _enable(self) -> None:
        # re-arming after stop()/emergency_stop(): the base class only clears its stop
        # request in run_schedule, so a later move_to/home would return at once
        self._stop_request.clear()
        self.link.transact(P.req_enable(True))

    # these two must work on a controller that just rebooted (new session)
    def _disable(self) -> None:
        self.link.transact(P.req_enable(False), check_session=False)

    def _emergency_stop(self) -> None:
        self.link.transact(P.req_estop(), check_session=False)

    def _stop(self) -> None:
        self.link.transact(P.req_stop())

    def _require_enabled(self, st: P.Status) -> None:
        if st.has(P.FLAG_WATCHDOG):
            raise DeviceFault(self.config.name, "host watchdog tripped on the controller: motor disabled")
        if st.has(P.FLAG_ESTOP):
            raise DeviceError(self.config.name, "emergency stop latched: call enable() to re-arm")
        if not st.has(P.FLAG_ENABLED):
            raise DeviceError(self.config.name, "motor not enabled: call enable() first")

    def _poll(self) -> Telemetry:
        st = self._status()
        c = self.sync.c[-1]
        vel = 0.0
        if self._last_poll is not None and c > self._last_poll[0]:
            dsteps = st.position - self._last_poll[1]
            vel = float(self.config.direction * dsteps / self.steps_per_motor_rev / self.config.ratio
                        / ((c - self._last_poll[0]) / self.sync.freq))
        self._last_poll = (c, st.position)
        errors = tuple(n for n in ("watchdog", "estop", "home_failed") if n in st.flag_names())
        m0, u0 = self._counters0
        return Telemetry(
            time_s=time.monotonic(), phase=float(self.steps_to_crank(st.position)), velocity_rps=vel,
            errors=errors,
            extra={"position_steps": st.position, "queue": st.queue_free, "missed": (st.missed - m0) & 0xFFFF,
                   "underruns": (st.underruns - u0) & 0xFFFF, "retransmits": self.link.retransmits,
                   "flags": "|".join(st.flag_names())})

    def _wait_idle(self, timeout_s: float) -> P.Status:
        """Poll until the motion ends; a timeout once ``timeout_s`` passed on both the host's
        clock and the controller's (a controller that lags the host gets its own time)."""
        deadline = time.monotonic() + timeout_s
        c0 = None
        while True:
            st = self._status()
            c0 = self.sync.c[-1] if c0 is None else c0
            if not st.has(P.FLAG_MOVING) and not st.has(P.FLAG_HOMING):
                return st
            self._require_enabled(st)
            if self._stop_request.is_set():
                self._stop()
                return self._status()
            if time.monotonic() > deadline and (self.sync.c[-1] - c0) / self.sync.freq > timeout_s:
                raise DeviceTimeout(self.config.name, f"motion did not finish within {timeout_s:.1f} s")
            time.sleep(0.01)

    # ----- homing ---------------------------------------------------------------------------
    def _home(self) -> None:
        self._stop_request.clear()
        st = self._status()
        self._require_enabled(st)
        if st.has(P.FLAG_MOVING):
            self._stop()
        if not self.use_index:
            # no sensor: the crank is at zero now (placed by hand / calibrated offset)
            self.link.transact(P.req_set_position(int(round(float(self.crank_to_steps(0.0))))))
            return
        max_rpm = self.config.max_rpm
        rpm = self.options.home_rpm if self.options.home_rpm is not None else min(30.0, max_rpm)
        steps_per_crank = self.steps_per_motor_rev * self.config.ratio
        rate = rpm / 60.0 * steps_per_crank  # microsteps/s
        interval = max(P.MIN_INTERVAL, int(round(P.TICK_HZ / rate)))
        max_steps = int(math.ceil(1.1 * steps_per_crank)) + 1
        # the crank turns positive while seeking
        d = P.DIR_POSITIVE if self.config.direction > 0 else P.DIR_NEGATIVE
        self.link.transact(P.req_home(d, interval, max_steps))
        st = self._wait_idle(max_steps * interval / P.TICK_HZ * 1.5 + 1.0)
        if st.has(P.FLAG_HOME_FAILED) or not st.has(P.FLAG_HOMED):
            raise DeviceFault(self.config.name, "index sensor not found within 1.1 crank revolutions "
                                                "(sensor unplugged, misaligned, or options.index wrong)")
        if abs(self.config.zero_offset) > 0:
            self._goto(0.0, rpm / 60.0)

    # ----- motion ---------------------------------------------------------------------------
    def _segments_for(self, t: np.ndarray, phase: np.ndarray, start_steps: int):
        """Segments that follow crank ``phase(t)`` from the current firmware position."""
        u = self.crank_to_steps(phase)
        # continue from where the motor is: the first target is the current position
        u = u - (np.floor(u[0] + 0.5) - start_steps)
        times, dirs = step_times(t, u)
        ticks = np.round(times * self.sync.freq).astype(np.int64)
        segs = compress(ticks, dirs, prev=0, tol=self.tolerance_ticks)
        final = start_steps + int(dirs.astype(np.int64).sum())
        return segs, final

    def _plan(self, t: np.ndarray, phase: np.ndarray, start_steps: int):
        """``_segments_for`` in a worker thread while this (the I/O) thread keeps the
        controller's watchdog fed: a long schedule on a loaded host can take longer to plan
        than ``watchdog_ms``, and a tripped watchdog would refuse the segments."""
        box: dict = {}

        def work():
            try:
                box["result"] = self._segments_for(t, phase, start_steps)
            except BaseException as e:  # handed to the I/O thread below
                box["error"] = e

        worker = threading.Thread(target=work, daemon=True, name=f"mechhw-plan-{self.config.name}")
        worker.start()
        every = min(0.1, self.watchdog_ms / 4000.0)
        while True:
            worker.join(every)
            if not worker.is_alive():
                break
            self._status()
        if "error" in box:
            raise box["error"]
        return box["result"]

    def _check_limits(self, t: np.ndarray, phase: np.ndarray) -> None:
        if len(t) < 2:
            return
        if np.any(np.diff(t) <= 0):
            raise DeviceError(self.config.name, "schedule times must increase")
        v = np.abs(np.diff(phase) / np.diff(t))
        limit = self.config.max_rpm / 60.0
        if float(v.max()) > limit * 1.02:
            raise DeviceError(self.config.name, f"schedule reaches {v.max() * 60:.1f} rpm at the crank, above "
                                                f"max_rpm = {self.config.max_rpm:g} ({self.config.source})")

    def _execute(self, t: np.ndarray, phase: np.ndarray, record=None) -> None:
        """Queue the motion ``phase(t)`` (t from 0) and keep the firmware fed until done."""
        st = self._status()
        self._require_enabled(st)
        if st.has(P.FLAG_MOVING):
            self._stop()
            st = self._status()
        segs, final = self._plan(t, phase, st.position)
        t_end = float(t[-1])
        m0, u0 = st.missed, st.underruns
        r0, lag0 = self.sync.reanchors, self.sync.reanchored_s
        freq = self.sync.freq  # the ticks per second the segments were planned with
        host_start = time.monotonic() + self._lead(segs)
        base_mcu = int(round(self.sync.mcu_at(host_start)))  # unwrapped tick of the schedule's t = 0
        _, data = self.link.transact(P.req_set_clock(base_mcu & 0xFFFFFFFF))
        qfree = data[0]
        i = 0
        frames = 0  # QUEUE_STEP exchanges
        dt = 1.0 / self.config.telemetry_hz
        # poll from now on (also during the lead: the firmware watchdog wants traffic);
        # samples are recorded from the first step on
        next_poll = time.monotonic()
        done_deadline = host_start + t_end + 2.0
        ends = host_start + np.array([s.end for s in segs] or [0]) / self.sync.freq  # host s
        while True:
            if self._stop_request.is_set():
                self._stop()
                return
            # keep the queue fed; the telemetry waits while less than a second is queued
            while i < len(segs) and qfree > 0 and (
                    time.monotonic() < next_poll or ends[i - 1 if i else 0] - time.monotonic() < 1.0):
                # up to SEGMENTS_PER_FRAME segments per exchange, never more than the queue takes
                batch = segs[i:i + min(P.SEGMENTS_PER_FRAME, qfree)]
                code, data = self.link.transact(
                    P.req_queue_steps([(P.DIR_POSITIVE if s.direction > 0 else P.DIR_NEGATIVE,
                                        s.interval, s.count, s.add) for s in batch]),
                    accept=(P.RSP_OK, P.RSP_ERR_QUEUE_FULL))
                if code == P.RSP_ERR_QUEUE_FULL:
                    qfree = 0
                    break
                qfree = data[0]
                i += len(batch)
                frames += 1
            now = time.monotonic()
            if now < next_poll and i < len(segs) and qfree > 0:
                continue
            if i < len(segs) and qfree > 0 and ends[i - 1 if i else 0] - now < 1.0:
                continue
            if now < next_poll:
                time.sleep(next_poll - now)
                now = time.monotonic()
            tr = now - host_start
            if record is not None and tr >= 0:
                sample = self._poll()
                # the schedule time at which the controller read its position, on its own clock
                # (the mapping its segments were planned with): a host stall around the request
                # cannot skew command against measurement, and a refit of the clock sync cannot
                # move a sample before the previous one
                tr = (self.sync.c[-1] - base_mcu) / freq
                record(tr, float(np.interp(tr, t, phase)), sample)
                st = self._last_status
            else:
                st = self._status()
            qfree = st.queue_free
            if st.has(P.FLAG_WATCHDOG) or not st.has(P.FLAG_ENABLED):
                self._require_enabled(st)
            if i >= len(segs) and not st.has(P.FLAG_MOVING) and tr >= t_end:
                break
            # overrun: 2 s past the end on the controller's clock (which a starved simulator
            # runs late against the host's) as well as on the host's
            if now > done_deadline and (self.sync.c[-1] - base_mcu) / freq > t_end + 2.0:
                raise DeviceTimeout(self.config.name, "motion overran its schedule by 2 s")
            next_poll = max(next_poll + dt, now + 0.25 * dt)
        if st.position != final:
            raise DeviceFault(self.config.name, f"controller ended at {st.position} microsteps, planned {final}: "
                                                "steps were lost (queue underrun or flush)")
        und = (st.underruns - u0) & 0xFFFF
        if und:
            raise DeviceFault(self.config.name, f"{und} queue underrun(s): the host could not keep the "
                                                "controller fed, motion timing is wrong")
        self.last_run = {"segments": len(segs), "queue_frames": frames, "missed": (st.missed - m0) & 0xFFFF,
                         "final_steps": final, "clock_reanchors": self.sync.reanchors - r0,
                         "clock_lag_s": self.sync.reanchored_s - lag0}

    def _lead(self, segs: list[Segment]) -> float:
        """Seconds between now and the first step: long enough to queue the early segments.

        The segments that fit the queue are sent SEGMENTS_PER_FRAME to an exchange;
        segment i goes out with exchange ``i // SEGMENTS_PER_FRAME + 1`` and must be on
        the controller before it starts, ``starts[i]`` after the first step. An exchange
        is budgeted at twice the mean round trip plus, on a link that has needed resends,
        twice its share of resend waits (the resend fraction so far times the second
        try's timeout).
        """
        n = min(len(segs), P.QUEUE_SIZE - 2)
        if n == 0:
            return self.lead_s
        starts = np.concatenate(([0], [s.end for s in segs[:n - 1]])) / self.sync.freq
        link = self.link
        resend = link.retransmits / max(link.sent, 1)
        per = 2.0 * max(link.mean_rtt, 0.002) + 2.0 * resend * link.wait_s(1)
        exchanges = np.arange(n) // P.SEGMENTS_PER_FRAME + 1
        need = float(np.max(exchanges * per - starts))
        return self.lead_s + max(0.0, need) + 2 * self.link.wait_s(0)

    def _move_to(self, phase: float, velocity_rps: float) -> None:
        self._stop_request.clear()  # this call's own lifetime (see _enable)
        self._goto(phase, velocity_rps)

    def _goto(self, phase: float, velocity_rps: float) -> None:
        st = self._status()
        here = float(self.steps_to_crank(st.position))
        v = min(abs(velocity_rps), self.config.max_rpm / 60.0)
        if v <= 0:
            raise DeviceError(self.config.name, "move_to needs a positive velocity")
        if self.move_profile is None:
            raise DeviceError(self.config.name, "move_to needs a move profile: open the driver with "
                                                "move_profile= (mechhw.jobs.drive.open_device passes the design's)")
        if phase == here:
            return
        t, x = self.move_profile(phase - here, v, self.config.max_accel)
        t, x = np.asarray(t, dtype=np.float64), np.asarray(x, dtype=np.float64)
        if len(t) < 2:
            return
        self._execute(t, here + x)

    def _command(self, phase: float, velocity_rps: float) -> None:
        st = self._status()
        here = float(self.steps_to_crank(st.position))
        dt = 1.0 / self.config.telemetry_hz
        if abs(phase - here) * self.steps_per_motor_rev * self.config.ratio < 0.5:
            return
        self._execute(np.array([0.0, dt]), np.array([here, phase]))

    def _run_schedule(self, schedule, record) -> None:
        t = np.asarray(schedule.time_s, dtype=np.float64)
        phase = np.asarray(schedule.phase, dtype=np.float64)
        if t.ndim != 1 or t.shape != phase.shape or len(t) < 2:
            raise DeviceError(self.config.name, "schedule needs matching 1-D time_s and phase arrays (n >= 2)")
        self._check_limits(t, phase)
        t = t - t[0]
        st = self._status()
        here = float(self.steps_to_crank(st.position))
        if abs(phase[0] - here) * self.steps_per_motor_rev * self.config.ratio >= 0.5:
            self._goto(float(phase[0]), self.config.max_rpm / 60.0)
        self._execute(t, phase, record)
