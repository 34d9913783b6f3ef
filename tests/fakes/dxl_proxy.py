"""A fault-injecting pty proxy between a Dynamixel client (the SDK) and the simulator.

The client opens ``proxy.port``; the proxy forwards instruction packets to the
simulator's pty unchanged and status packets back, except where a fault was armed:

* ``drop_replies(n)``    swallow the next n status packets (client times out)
* ``drop_bytes(n)``      cut n bytes out of the next status packet (client sees it short)
* ``corrupt_replies(n)`` flip one payload bit in the next n status packets (CRC fails)
* ``delay_replies(s, n)`` hold the next n status packets s seconds (past the timeout)
* ``inject_before_reply(raw)`` send raw bytes (e.g. a stale status packet) just before
  the next status packet
* ``vanish()``           close the client's pty as if the USB adapter was unplugged
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

from mechhw.drivers.dynamixel import protocol as P


class DxlFaultProxy:
    def __init__(self, upstream_port: str):
        self.up = os.open(upstream_port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.up)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.port = os.ttyname(self.slave)
        self._lock = threading.Lock()
        self._drop = 0
        self._cut = 0
        self._corrupt = 0
        self._delay = (0.0, 0)
        self._held: list[tuple[float, bytes]] = []
        self._inject = b""
        self._deframer = P.Deframer()
        self.replies_seen = 0
        self.faults_done = 0
        self._stop = threading.Event()
        self._vanished = False
        self._thread = threading.Thread(target=self._loop, name="dxl-fault-proxy", daemon=True)
        self._thread.start()

    # ----- arming faults ---------------------------------------------------------------------
    def drop_replies(self, n: int = 1) -> None:
        with self._lock:
            self._drop += n

    def drop_bytes(self, n: int = 3) -> None:
        with self._lock:
            self._cut += n

    def corrupt_replies(self, n: int = 1) -> None:
        with self._lock:
            self._corrupt += n

    def delay_replies(self, seconds: float, n: int = 1) -> None:
        with self._lock:
            self._delay = (seconds, n)

    def inject_before_reply(self, raw: bytes) -> None:
        with self._lock:
            self._inject = raw

    def vanish(self) -> None:
        """Close the client-side pty (both ends): the client's next read/write fails."""
        with self._lock:
            self._vanished = True
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        with self._lock:
            fds = [self.up] + ([] if self._vanished else [self.master, self.slave])
            self._vanished = True
        for fd in fds:
            try:
                os.close(fd)
            except OSError:
                pass

    # ----- forwarding ------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                if self._vanished:
                    fds = [self.up]
                else:
                    fds = [self.up, self.master]
            timeout = 0.001 if self._held else 0.01
            try:
                r, _, _ = select.select(fds, [], [], timeout)
            except (OSError, ValueError):
                continue
            if self.master in r:
                try:
                    data = os.read(self.master, 4096)
                    os.write(self.up, data)
                except OSError:
                    pass
            if self.up in r:
                try:
                    data = os.read(self.up, 4096)
                except OSError:
                    data = b""
                for pkt in self._deframer.feed(data):
                    self._reply(P.build_status(pkt.dxl_id, pkt.error, pkt.data))
            self._release_held()

    def _reply(self, raw: bytes) -> None:
        self.replies_seen += 1
        with self._lock:
            if self._drop:
                self._drop -= 1
                self.faults_done += 1
                return
            if self._cut:
                raw = raw[:7] + raw[7 + self._cut:]
                self._cut = 0
                self.faults_done += 1
            elif self._corrupt:
                self._corrupt -= 1
                b = bytearray(raw)
                b[-3] ^= 0x01
                raw = bytes(b)
                self.faults_done += 1
            if self._inject:
                raw = self._inject + raw
                self._inject = b""
                self.faults_done += 1
            seconds, n = self._delay
            if n:
                self._delay = (seconds, n - 1)
                self._held.append((time.monotonic() + seconds, raw))
                self.faults_done += 1
                return
        self._send(raw)

    def _release_held(self) -> None:
        now = time.monotonic()
        due = [h for h in self._held if h[0] <= now]
        self._held = [h for h in self._held if h[0] > now]
        for _, raw in due:
            self._send(raw)

    def _send(self, raw: bytes) -> None:
        with self._lock:
            if self._vanished:
                return
            try:
                os.write(self.master, raw)
            except OSError:
                pass
