"""I/O shell of the simulated Dynamixel bus: a pty that speaks Protocol 2.0.

Only moves bytes: decoding is ``dynamixel.protocol``, behaviour is ``dxl_bus``/``servo``. A
pty has no baud rate, so wire time is modelled here: a request is "received" when its
last byte would have arrived (``bytes * 10 / baud`` after it was written), and each
status packet is written out when its last byte would have been sent
(return delay + ``bytes * 10 / baud`` after the bus is free).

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
        self._deframer = P.Deframer()
        self._out: list[tuple[float, int, bytes]] = []  # (due time, seq, bytes)
        self._seq = 0
        self._bus_free = 0.0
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
                if self._out:
                    timeout = max(0.0, min(timeout, self._out[0][0] - now))
                r, _, _ = select.select([self.master, self._wake_r], [], [], timeout)
                now = self.clock()
                if self.master in r:
                    try:
                        data = os.read(self.master, 4096)
                    except (BlockingIOError, InterruptedError):
                        data = b""
                    if data:
                        self.bytes_in += len(data)
                        self._received(data, now)
                self._flush_due(self.clock())
                if not self._out:
                    self.bus.advance(self.clock())
        except BaseException as e:  # kept for tests; the thread must not die silently
            self.error = e

    def _received(self, data: bytes, now: float) -> None:
        baud = self.bus.baud
        for pkt in self._deframer.feed(data):
            n = 10 + len(pkt.params)  # unstuffed size: close enough for timing
            t_rx = max(now, self._bus_free) + (wire_time(n, baud) if self.model_wire_time else 0.0)
            self._bus_free = t_rx
            for delay, reply in self.bus.handle(pkt, t_rx):
                start = self._bus_free + (delay if self.model_wire_time else 0.0)
                end = start + (wire_time(len(reply), baud) if self.model_wire_time else 0.0)
                self._bus_free = end
                self._seq += 1
                heapq.heappush(self._out, (end, self._seq, reply))

    def _flush_due(self, now: float) -> None:
        while self._out and self._out[0][0] <= now:
            _, _, reply = heapq.heappop(self._out)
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
    if isinstance(load, CrankPlant) and len(tuple(ids)) != 1:
        raise ValueError("a crank plant is one mechanism: give it to a single servo")
    t0 = clock()
    servos = [
        ServoSim(model, dxl_id=i, baud=baud, plant=load, ratio=ratio, direction=direction,
                 params=params or ServoParams(), t0=t0)
        for i in ids
    ]
    return DxlPtyServer(DxlBus(servos, baud=baud), clock=clock, model_wire_time=model_wire_time)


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
