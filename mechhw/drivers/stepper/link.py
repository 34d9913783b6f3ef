"""Link layer of the stepper controller: frames, sequence numbers, retransmission.

One request in flight over a pyserial-like port (``read``, ``write``, ``in_waiting``).
The firmware answers a repeated sequence number from its cache without executing the
command again, so a lost reply is fixed by sending the same frame once more.
"""

from __future__ import annotations

import random
import threading
import time

from mechhw.errors import DeviceFault, DeviceTimeout, PortLost
from mechhw.firmware import protocol as P


class Link:
    """Request/response over a pyserial-like port, one request in flight.

    ``reply_timeout`` (s) is the least wait for an answer before the same frame (same
    seq) is sent again, at most ``retries`` times. The wait follows the measured round
    trips (RFC 6298 style: smoothed RTT + 4 x its deviation, sampled only from exchanges
    that needed no retransmission) and doubles with each retransmission of one frame, up
    to 4x: a loaded host or a starved simulator gets more patience, a clean link keeps
    the short timeout. ``session`` (set after CONNECT) is checked in every reply: a
    reply with another session means the firmware rebooted and lost its state.
    """

    def __init__(self, port, device: str, baud: int = P.BAUD, reply_timeout: float | None = None,
                 retries: int = 6):
        self.port = port
        self.device = device
        # wire time of a maximal request + reply, twice, plus USB/pty latency
        wire = 2 * 2 * P.MAX_FRAME * 10 / float(baud)
        self.reply_timeout = reply_timeout if reply_timeout is not None else 0.050 + wire
        self.retries = retries
        self.session = 0
        self.seq = random.randrange(256)
        self.decoder = P.FrameDecoder()
        self.lock = threading.Lock()
        # counters (for telemetry and tests)
        self.sent = 0
        self.retransmits = 0
        self.naks = 0
        self.timeouts = 0
        self.mean_rtt = 0.004  # s, moving average of successful exchanges (retries included)
        self.srtt: float | None = None  # s, smoothed RTT of first-try exchanges
        self.rttvar = 0.0

    def wait_s(self, attempt: int = 0) -> float:
        """Reply timeout (s) of the ``attempt``-th send of a frame (0 = first)."""
        rto = self.reply_timeout if self.srtt is None else max(self.reply_timeout, self.srtt + 4 * self.rttvar)
        return rto * min(2.0 ** attempt, 4.0)

    def _sample_rtt(self, rtt: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar += 0.25 * (abs(self.srtt - rtt) - self.rttvar)
            self.srtt += 0.125 * (rtt - self.srtt)

    @property
    def bad_replies(self) -> int:
        return self.decoder.errors

    def _io(self, fn, *args):
        try:
            return fn(*args)
        except OSError as e:  # serial.SerialException is an OSError subclass in pyserial 3
            raise PortLost(self.device, f"serial port lost ({type(e).__name__}: {e}); motor state unknown, "
                                        "check the cable and the controller") from e

    def _read_some(self, deadline: float) -> bytes:
        p = self.port
        n = self._io(lambda: p.in_waiting)
        if n:
            return self._io(p.read, n)
        # block briefly (the port's own timeout bounds it)
        data = self._io(p.read, 1)
        if not data and time.monotonic() > deadline:
            return b""
        return data

    def transact(self, payload: bytes, timeout: float | None = None, check_session: bool = True,
                 accept: tuple[int, ...] = (P.RSP_OK,)) -> tuple[int, bytes]:
        """Send ``payload`` and return ``(code, data)`` of the matching reply.

        Raises DeviceTimeout after ``retries`` retransmissions, DeviceFault on a
        session mismatch (firmware reset) or a code not in ``accept``.
        """
        with self.lock:
            self.seq = (self.seq + 1) & 0xFF
            seq = self.seq
            frame = P.encode_frame(seq, payload)
            t_first = time.monotonic()
            waited = 0.0
            for attempt in range(self.retries + 1):
                wait = timeout if timeout is not None else self.wait_s(attempt)
                waited += wait
                if attempt:
                    self.retransmits += 1
                    # a leading sync byte ends any partial frame on the MCU side
                    self._io(self.port.write, bytes((P.SYNC,)) + frame)
                else:
                    self._io(self.port.write, frame)
                self.sent += 1
                t_sent = time.monotonic()
                deadline = t_sent + wait
                reply = None
                # read until the reply, or until the deadline has passed AND a read found the line
                # empty: a host stalled past the deadline still takes the reply that is waiting
                while True:
                    bad_before = self.decoder.errors
                    data = self._read_some(deadline)
                    for rseq, rpl in self.decoder.feed(data):
                        if len(rpl) < 2:
                            continue
                        if rpl[0] == P.RSP_NAK:
                            self.naks += 1
                            reply = reply if reply is not None else "nak"  # a reply beats a stale NAK
                            continue
                        if rseq == seq:
                            reply = rpl
                    now = time.monotonic()
                    if reply is not None or (not data and now >= deadline) or now >= deadline + wait:
                        break
                    if self.decoder.errors != bad_before:
                        # a damaged reply: the decoder resynchronises on the next valid frame;
                        # give the rest of it a few ms to drain, then ask again
                        deadline = min(deadline, time.monotonic() + 0.008)
                if reply is None:
                    self.timeouts += 1
                    continue
                if isinstance(reply, str):
                    continue
                code, session, data = reply[0], reply[1], bytes(reply[2:])
                now = time.monotonic()
                self.mean_rtt += 0.1 * ((now - t_first) - self.mean_rtt)
                if attempt == 0:
                    self._sample_rtt(now - t_sent)
                if check_session and self.session and session != self.session:
                    raise DeviceFault(self.device, f"controller reset detected (session {session}, expected "
                                                   f"{self.session}): it rebooted and lost its queue and position")
                if code not in accept:
                    raise DeviceFault(self.device, f"command 0x{payload[0]:02x} refused: "
                                                   f"{P.RSP_NAMES.get(code, hex(code))}")
                return code, data
            raise DeviceTimeout(self.device, f"no valid reply to command 0x{payload[0]:02x} after "
                                             f"{self.retries + 1} tries in {waited * 1000:.0f} ms: controller "
                                             "unpowered, wrong port or baud rate?")
