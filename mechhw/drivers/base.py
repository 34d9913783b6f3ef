"""CrankDriver: the one interface every motor that turns the input crank implements.

Units at this API are crank revolutions and seconds. The motor-to-crank transmission
(``ratio`` motor revolutions per crank revolution), ``direction`` and ``zero_offset``
come from the device config and calibration; device units (ticks, 0.229 rpm,
microsteps, mA) are converted inside the concrete drivers only.

All bus traffic runs on one I/O thread owned by the driver: the public methods hand a
call to that thread and wait for its result, so they are safe to call from any thread
(the GUI does). Public methods wrap private hooks (``enable`` -> ``_enable``) that the
concrete drivers implement and that always run on the I/O thread.
"""

from __future__ import annotations

import abc
import concurrent.futures
import dataclasses
import queue
import threading
import time
from typing import Callable

from mechhw.errors import DeviceError


@dataclasses.dataclass(frozen=True)
class DeviceConfig:
    """A device file (``configs/devices/*.toml``) after validation.

    ``port`` is a serial device path, a pyserial URL (``socket://host:port``), or
    ``"sim"`` to start the bundled simulator of this kind in-process on a pty (the code
    above the port is then identical; see ``transport``).
    """

    name: str
    kind: str  # "dynamixel" | "stepper"
    port: str
    baud: int
    ratio: float = 1.0  # motor revolutions per crank revolution
    direction: int = 1  # +1: motor positive turns the crank positive
    zero_offset: float = 0.0  # crank revs; crank = direction * motor / ratio - zero_offset
    max_rpm: float = 60.0  # crank speed limit
    max_accel: float = 2.0  # crank rev/s^2
    telemetry_hz: float = 100.0
    options: dict = dataclasses.field(default_factory=dict)  # kind-specific
    sim: dict = dataclasses.field(default_factory=dict)  # simulated imperfections ([sim], port = "sim" only)
    source: str = "<config>"  # file the config came from, for messages

    def motor_to_crank(self, motor_rev: float) -> float:
        return self.direction * motor_rev / self.ratio - self.zero_offset

    def crank_to_motor(self, crank_rev: float) -> float:
        return (crank_rev + self.zero_offset) * self.ratio * self.direction

    def crank_torque(self, motor_torque_Nm: float) -> float:
        """Torque at the crank from torque at the motor shaft (ideal transmission)."""
        return motor_torque_Nm * self.ratio * self.direction


@dataclasses.dataclass
class Telemetry:
    """One sample of the crank's state, in crank units. ``None`` = not measured."""

    time_s: float
    phase: float  # crank revolutions, unwrapped (continuous over many turns)
    velocity_rps: float  # crank revolutions per second
    torque_Nm: float | None = None  # at the crank
    current_A: float | None = None
    voltage_V: float | None = None
    temperature_C: float | None = None
    errors: tuple[str, ...] = ()
    extra: dict = dataclasses.field(default_factory=dict)  # device-specific columns




class WallClock:
    """Real time: ``now()`` is ``time.monotonic()`` (s), ``sleep(s)`` is ``time.sleep``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class VirtualClock:
    """Simulated time (s) shared by a driver and an in-process simulator.

    Only ``sleep`` moves it, and at once: a wait costs no real time and the host's own
    slowness costs no simulated time, so a run on a simulated device gives the same
    result on an idle and on a busy machine. ``listen(fn)`` registers ``fn(t)``, called
    in the sleeping thread after every advance (the simulator steps its physics there).
    """

    def __init__(self, t0: float = 0.0):
        self._t = float(t0)
        self._lock = threading.Lock()
        self._listeners: list[Callable[[float], None]] = []

    def now(self) -> float:
        return self._t

    def sleep(self, seconds: float) -> None:
        with self._lock:
            if seconds > 0:
                self._t += seconds
            t = self._t
        for fn in list(self._listeners):
            fn(t)

    def listen(self, fn: Callable[[float], None]) -> None:
        self._listeners.append(fn)


class CrankDriver(abc.ABC):
    """A motor turning the input crank. Context manager; ``close()`` is idempotent.

    Subclasses implement the ``_hooks``; they run on the driver's I/O thread.
    """

    #: device-specific telemetry columns written after the common ones
    extra_columns: tuple[str, ...] = ()

    def __init__(self, config: DeviceConfig, clock=None):
        """``clock``: the driver's time source (``now()`` s, ``sleep(s)``); default :class:`WallClock`."""
        self.config = config
        self.clock = clock if clock is not None else WallClock()
        self._calls: queue.Queue = queue.Queue()
        self._closed = False
        self._close_lock = threading.Lock()
        self._stop_request = threading.Event()
        self._estop_request = threading.Event()
        self._thread = threading.Thread(target=self._io_loop, name=f"mechhw-io-{config.name}", daemon=True)
        self._thread.start()
        try:
            self._call(self._open)
        except BaseException:
            self._shutdown_thread()
            raise

    # ----- the I/O thread -------------------------------------------------------------
    def _io_loop(self) -> None:
        while True:
            item = self._calls.get()
            if item is None:
                return
            fn, args, fut = item
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn(*args))
            except BaseException as e:  # delivered to the caller's thread
                fut.set_exception(e)

    def _call(self, fn: Callable, *args):
        if threading.current_thread() is self._thread:
            return fn(*args)
        if not self._thread.is_alive():
            raise DeviceError(self.config.name, "driver is closed")
        fut: concurrent.futures.Future = concurrent.futures.Future()
        self._calls.put((fn, args, fut))
        return fut.result()

    def _shutdown_thread(self) -> None:
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._calls.put(None)
            self._thread.join(timeout=5.0)

    # ----- lifecycle --------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        """Stop the motor, remove power and release the port. Safe to call twice."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._stop_request.set()
        try:
            if self._thread.is_alive():
                self._call(self._safe_close)
        finally:
            self._shutdown_thread()

    def _safe_close(self) -> None:
        try:
            self._safe_stop()
        finally:
            self._close()

    def _safe_stop(self) -> None:
        """Best effort: motor stopped and unpowered; never raises."""
        for hook in (self._emergency_stop, self._disable):
            try:
                hook()
            except Exception:
                pass

    # ----- public API (thread-safe) -------------------------------------------------------
    def _clear_stop(self) -> None:
        """A new command after stop()/emergency_stop() is meant to move again."""
        self._stop_request.clear()
        self._estop_request.clear()

    def enable(self) -> None:
        self._clear_stop()
        self._call(self._enable)

    def disable(self) -> None:
        self._call(self._disable)

    def home(self) -> None:
        """Find crank zero (index sensor or calibrated offset); ends at phase 0."""
        self._clear_stop()
        self._call(self._home)

    def move_to(self, phase: float, velocity_rps: float | None = None) -> None:
        """Move to an absolute crank phase (revolutions) and wait until there."""
        v = velocity_rps if velocity_rps is not None else self.config.max_rpm / 60.0
        self._clear_stop()
        self._call(self._move_to, float(phase), float(v))

    def stop(self) -> None:
        """Decelerate to rest and hold (motor stays powered)."""
        self._stop_request.set()
        self._call(self._stop)

    def emergency_stop(self) -> None:
        """Stop at once and remove motor power. Callable from any thread, even mid-run:
        a running schedule sees the request at its next tick and cuts power there."""
        self._estop_request.set()
        self._stop_request.set()
        self._call(self._safe_stop)

    def telemetry(self) -> Telemetry:
        return self._call(self._poll)

    def run_schedule(self, schedule, log_path=None, on_sample: Callable[[float, Telemetry], None] | None = None):
        """Stream a schedule (``.time_s``, ``.phase`` in crank revs) to the motor.

        Returns the list of ``(time_s, phase_cmd, Telemetry)`` samples. On any failure
        the motor is stopped and unpowered, the log keeps every row up to the fault and
        a DeviceError naming the device is raised.
        """
        self._clear_stop()
        from mechhw.files.runlog import RunLog  # the run log is a user file: written in files/

        log = RunLog(log_path, self.extra_columns) if log_path else None
        samples: list = []

        def record(t: float, cmd: float, s: Telemetry) -> None:
            samples.append((t, cmd, s))
            if log:
                log.write(t, cmd, s)
            if on_sample:
                on_sample(t, s)

        try:
            self._call(self._run_schedule, schedule, record)
        except BaseException as e:
            # Ctrl-C or a fault: end the loop at its next tick, then cut power
            self._estop_request.set()
            self._stop_request.set()
            self._call(self._safe_stop)
            if isinstance(e, DeviceError):
                raise
            raise DeviceError(self.config.name, f"run aborted: {e}") from e
        finally:
            if log:
                log.close()
        return samples

    # ----- default streaming: one setpoint per telemetry tick -------------------------------
    def _run_schedule(self, schedule, record) -> None:
        """Send the interpolated setpoint each tick and read telemetry back.

        Runs on the I/O thread. Drivers that queue motion on the device (the stepper)
        override this.
        """
        import numpy as np

        t_end = float(schedule.time_s[-1])
        dt = 1.0 / self.config.telemetry_hz
        vel = np.gradient(schedule.phase, schedule.time_s) if len(schedule.time_s) > 1 else np.zeros(1)
        clock = self._clock()
        t0 = clock()
        while not self._stop_request.is_set():
            t = clock() - t0
            if t > t_end:
                break
            cmd = float(np.interp(t, schedule.time_s, schedule.phase))
            v = float(np.interp(t, schedule.time_s, vel))
            self._command(cmd, v)
            record(t, cmd, self._poll())
            # next tick on the grid t0 + k dt after now: an overrun skips ticks, no burst
            rest = t0 + (np.floor((clock() - t0) / dt) + 1) * dt - clock()
            if rest > 0:
                self._sleep(rest)
        if self._estop_request.is_set():
            self._safe_stop()  # emergency: power off here, no controlled deceleration
        else:
            self._stop()

    def _clock(self) -> Callable[[], float]:
        """The time source of the streaming loop: ``self.clock.now``."""
        return self.clock.now

    def _sleep(self, seconds: float) -> None:
        """Wait on the driver's clock."""
        self.clock.sleep(seconds)

    # ----- hooks ---------------------------------------------------------------------------
    @abc.abstractmethod
    def _open(self) -> None: ...

    @abc.abstractmethod
    def _close(self) -> None: ...

    @abc.abstractmethod
    def _enable(self) -> None: ...

    @abc.abstractmethod
    def _disable(self) -> None: ...

    @abc.abstractmethod
    def _home(self) -> None: ...

    @abc.abstractmethod
    def _move_to(self, phase: float, velocity_rps: float) -> None: ...

    @abc.abstractmethod
    def _command(self, phase: float, velocity_rps: float) -> None:
        """Set the crank setpoint for this tick (phase in revs, feed-forward velocity)."""

    @abc.abstractmethod
    def _poll(self) -> Telemetry: ...

    @abc.abstractmethod
    def _stop(self) -> None: ...

    @abc.abstractmethod
    def _emergency_stop(self) -> None: ...
