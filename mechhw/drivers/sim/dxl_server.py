"""I/O shells of the simulated Dynamixel bus: a pty that speaks Protocol 2.0, or a direct link.

Only moves bytes: decoding is ``dynamixel.protocol``, behaviour is ``dxl_bus``/``servo``. A
pty has no baud rate, so wire time is modelled here (``BusTiming``): a request is
"received" when its last byte would have arrived (``bytes * 10 / baud`` after it was
written), and each status packet is due when its last byte would have been sent
(return delay + ``bytes * 10 / baud`` after the bus is free).

Two shells share that timing: ``DxlPtyServer`` serves the bus on a pty from a thread (what
``mechhw sim dxl`` runs, for any client in any process), and ``DxlDirectLink`` is a
pyserial-like port object that answers in the caller's own thread, on the caller's clock
(what a driver with ``port = "sim"`` uses: no thread to starve, and with a simulated clock,
``base.VirtualClock``, a run does not depend on how busy the host is).

Pty rules (see docs/dynamixel.md): the slave side is put in raw mode here, so bytes
are never cooked even before a client opens it, and the slave fd stays open for the
server's lifetime so the master never reads EIO while a client re-opens the port.
"""

from __future__ import annotations

import heapq
import os
import select
import threading
import time
import tty
from typing import Callable

from mechhw.drivers.dynamixel import protocol as P
from mechhw.drivers.sim.dxl_bus import DxlBus
from mechhw.drivers.sim.plant import CrankPlant
from mechhw.drivers.sim.servo import ServoParams, ServoSim

TICK_S = 0.002  # physics/watchdog advance when the bus is idle


def wire_time(n_bytes: int, baud: int) -> float:
    """Seconds to send n bytes at baud with 8N1 framing (10 bits per byte)."""
    return n_bytes * 10.0 / baud


class BusTiming:
    """Wire timing of one bus: requests in at their arrival time, replies out when due.

    ``feed(data, now)`` decodes request bytes written at ``now`` (s) and queues the
    servos' status packets; ``pop_due(now)`` returns the packets whose last byte is on
    the wire by ``now``, in order; ``next_due`` is the earliest pending due time or None.
    """

    def __init__(self, bus: DxlBus, model_wire_time: bool = True):
        self.bus = bus
        self.model_wire_time = model_wire_time
        self._deframer = P.Deframer()
        self._out: list[tuple[float, int, bytes]] = []  # (due time, seq, bytes)
        self._seq = 0
        self._bus_free = 0.0

    def feed(self, data: bytes, now: float) -> None:
        baud = self.bus.baud
        wire = self.model_wire_time
        for pkt in self._deframer.feed(data):
            n = 10 + len(pkt.params)  # unstuffed size: close enough for timing
            t_rx = max(now, self._bus_free) + (wire_time(n, baud) if wire else 0.0)
            self._bus_free = t_rx
            for delay, reply in self.bus.handle(pkt, t_rx):
                start = self._bus_free + (delay if wire else 0.0)
                end = start + (wire_time(len(reply), baud) if wire else 0.0)
                self._bus_free = end
                self._seq += 1
                heapq.heappush(self._out, (end, self._seq, reply))

    @property
    def next_due(self) -> float | None:
        return self._out[0][0] if self._out else None

    def pop_due(self, now: float) -> list[bytes]:
        out = []
        while self._out and self._out[0][0] <= now:
            out.append(heapq.heappop(self._out)[2])
        return out


class DxlDirectLink:
    """The simulated bus as a pyserial-like port in this process: no pty, no thread.

    ``write`` decodes the request and lets the servos answer at once, stamped on ``clock``
    (an object with ``now()`` s and ``sleep(s)``: ``base.WallClock`` or ``base.VirtualClock``);
    ``read`` hands out the reply bytes whose last byte is due by ``clock.now()``;
    ``due_in()`` says how long until the next one (None: nothing will come, since every
    reply is computed when its request is written). A clock with ``listen`` (the virtual
    one) also advances the physics on every sleep, so the servos move while the host waits.
    ``port`` names the link in messages.
    """

    def __init__(self, bus: DxlBus, clock, model_wire_time: bool = True):
        self.bus = bus
        self.clock = clock
        self.port = f"sim ({', '.join(sorted({s.model.name for s in bus.servos}))}, in-process)"
        self.timing = BusTiming(bus, model_wire_time)
        self._buf = bytearray()
        self._lock = threading.RLock()
        self.is_open = True
        self.timeout = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self.error: BaseException | None = None
        if hasattr(clock, "listen"):
            clock.listen(self._advance)

    @property
    def servos(self) -> list[ServoSim]:
        return self.bus.servos

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def _advance(self, t: float) -> None:
        with self._lock:
            if self.is_open:
                self.bus.advance(t)

    def _collect(self) -> None:
        for reply in self.timing.pop_due(self.clock.now()):
            self._buf += reply
            self.bytes_out += len(reply)

    # ----- the pyserial subset the SDK's PortHandler uses ---------------------------------
    def write(self, data) -> int:
        data = bytes(data)
        with self._lock:
            self.bytes_in += len(data)
            self.timing.feed(data, self.clock.now())
        return len(data)

    def read(self, size: int = 1) -> bytes:
        with self._lock:
            self._collect()
            out = bytes(self._buf[:size])
            del self._buf[:size]
            return out

    @property
    def in_waiting(self) -> int:
        with self._lock:
            self._collect()
            return len(self._buf)

    def due_in(self) -> float | None:
        """Seconds until the next reply byte is due (0 if one is waiting); None if none will come."""
        with self._lock:
            if self._buf:
                return 0.0
            due = self.timing.next_due
            return None if due is None else max(0.0, due - self.clock.now())

    def reset_input_buffer(self) -> None:
        with self._lock:
            self._collect()
            self._buf.clear()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        """Close the port; the servos stay (the driver's reopen on a baud change keeps them)."""
        self.is_open = False

    def open(self) -> None:
        self.is_open = True


class DxlPtyServer:
    """Serve a :class:`DxlBus` on a fresh pty from a background thread.

    ``port`` is the slave path for clients (``/dev/pts/N``). ``clock`` is a monotonic
    clock in seconds shared with the servo physics. Use as a context manager or call
    ``close()``.
    """

    def __init__(self, bus: DxlBus, clock: Callable[[], float] = time.monotonic, model_wire_time: bool = True):
        self.bus = bus
        self.clock = clock
        self.model_wire_time = model_wire_time
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        os.set_blocking(self.master, False)
        self.timing = BusTiming(bus, model_wire_time)
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self.bytes_in = 0
        self.bytes_out = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, name="mechhw-dxl-sim", daemon=True)
        self._thread.start()

    @property
    def servos(self) -> list[ServoSim]:
        return self.bus.servos

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        for fd in (self.master, self.slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    # ----- the loop ---------------------------------------------------------------------
    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                now = self.clock()
                timeout = TICK_S
                due = self.timing.next_due
                if due is not None:
                    timeout = max(0.0, min(timeout, due - now))
                r, _, _ = select.select([self.master, self._wake_r], [], [], timeout)
                now = self.clock()
                if self.master in r:
                    try:
                        data = os.read(self.master, 4096)
                    except (BlockingIOError, InterruptedError):
                        data = b""
                    if data:
                        self.bytes_in += len(data)
                        self.timing.feed(data, now)
                self._flush_due(self.clock())
                if self.timing.next_due is None:
                    self.bus.advance(self.clock())
        except BaseException as e:  # kept for tests; the thread must not die silently
            self.error = e

    def _flush_due(self, now: float) -> None:
        for reply in self.timing.pop_due(now):
            try:
                os.write(self.master, reply)
                self.bytes_out += len(reply)
            except BlockingIOError:
                pass  # client not reading: a real bus would also lose it


def start_sim(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load=None,
              ratio: float = 1.0, direction: int = 1, params: ServoParams | None = None,
              clock: Callable[[], float] = time.monotonic, model_wire_time: bool = True) -> DxlPtyServer:
    """Start servos with the given IDs (pre-configured to ``baud``) on a new pty.

    ``load`` is what each servo turns: a ``load(phase_rev, speed_rps)`` callable at the
    crank (N m; every servo gets its own rigid crank with it), or one ``CrankPlant``
    (``plant.py``; one servo only). ``ratio``/``direction`` map servo output revs to crank revs.
    """
    bus = make_bus(model, ids, baud, load, ratio, direction, params, clock())
    return DxlPtyServer(bus, clock=clock, model_wire_time=model_wire_time)


def make_bus(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load=None, ratio: float = 1.0,
             direction: int = 1, params: ServoParams | None = None, t0: float = 0.0) -> DxlBus:
    """Servos with the given IDs (pre-configured to ``baud``) on one bus, their time starting at t0 (s)."""
    if isinstance(load, CrankPlant) and len(tuple(ids)) != 1:
        raise ValueError("a crank plant is one mechanism: give it to a single servo")
    servos = [
        ServoSim(model, dxl_id=i, baud=baud, plant=load, ratio=ratio, direction=direction,
                 params=params or ServoParams(), t0=t0)
        for i in ids
    ]
    return DxlBus(servos, baud=baud)


def direct_sim(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load=None, ratio: float = 1.0,
               direction: int = 1, params: ServoParams | None = None, clock=None,
               model_wire_time: bool = True) -> DxlDirectLink:
    """Like ``start_sim`` but as a :class:`DxlDirectLink` on ``clock`` (default: the wall clock)."""
    if clock is None:
        from mechhw.drivers.base import WallClock

        clock = WallClock()
    bus = make_bus(model, ids, baud, load, ratio, direction, params, clock.now())
    return DxlDirectLink(bus, clock, model_wire_time=model_wire_time)


def serve(model: str = "XM430-W350", ids=(1,), baud: int = 1_000_000, load=None,
          ratio: float = 1.0, out=print) -> int:
    """Run a simulated bus until SIGINT/SIGTERM; the first line written is ``port: /dev/pts/N``.

    ``load``: a ``load(phase_rev, speed_rps)`` callable (N m at the crank) or None.
    """
    import signal

    from mechhw.drivers.dynamixel import table as T
    from mechhw.errors import InputError

    if model not in T.MODELS:
        raise InputError("--model", "model", f"unknown model {model!r}; known: {', '.join(T.MODELS)}")
    if baud not in T.BAUD_RATES.values():
        raise InputError("--baud", "baud", f"{baud} is not a Dynamixel baud rate ({sorted(T.BAUD_RATES.values())})")
    for i in ids:
        if not 0 <= i <= 252:
            raise InputError("--id", "id", f"Dynamixel IDs are 0..252, got {i}")
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with start_sim(model, ids=tuple(ids), baud=baud, load=load, ratio=ratio) as srv:
            out(f"port: {srv.port}", flush=True)
            out(f"serving {model} ID {', '.join(map(str, ids))} at {baud} baud; Ctrl-C to stop", flush=True)
            while not stop.wait(0.2):
                if srv.error is not None:
                    raise srv.error
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0
