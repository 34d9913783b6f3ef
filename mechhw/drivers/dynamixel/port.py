"""The Dynamixel SDK's PortHandler with timeouts from the baud rate, on any transport.

``make_port_handler`` subclasses dynamixel-sdk's PortHandler: the packet timeout is
computed from the baud rate (not the SDK's 34 ms floor), ``readPort`` waits on
``select`` instead of busy-polling, and the port is opened by ``drivers.transport`` so a
device path, a pty and a pyserial URL (``socket://host:port``) all work.
"""

from __future__ import annotations

import os
import select
import time

from mechhw.drivers import transport


def usb_latency_ms(port: str) -> float | None:
    """The FTDI latency timer of a /dev/ttyUSB* port from sysfs (ms), or None if unknown."""
    name = os.path.basename(os.path.realpath(port))
    path = f"/sys/bus/usb-serial/devices/{name}/latency_timer"
    try:
        with open(path) as f:
            return float(f.read().strip())
    except (OSError, ValueError):
        return None


def _port_errors() -> tuple[type[BaseException], ...]:
    import termios

    errs: list = [OSError, termios.error]
    try:
        import serial

        errs.append(serial.SerialException)
    except ImportError:  # pragma: no cover - pyserial comes with dynamixel-sdk
        pass
    return tuple(errs)


PORT_ERRORS = _port_errors()


def make_port_handler(sdk, name: str, baud: int, latency_s: float, margin_s: float, device: str = "dynamixel",
                      source: str = "<config>", clock=None, link=None):
    """A PortHandler whose packet timeout is computed from the baud rate, not a 34 ms floor.

    Timeout = wire time of the expected reply plus a request allowance
    (``(n + 20) * 10 / baud``) + 2 × USB latency + margin, measured on ``clock``
    (``now()`` s, ``sleep(s)``; default the wall clock). ``readPort`` waits on ``select``
    instead of busy-polling the SDK's ``timeout=0`` port. ``link``: a port object to use
    instead of opening ``name`` (the in-process simulator's ``DxlDirectLink``); its
    ``due_in()`` tells how long to wait for the next reply byte.
    """
    if clock is None:
        from mechhw.drivers.base import WallClock

        clock = WallClock()

    class TimedPortHandler(sdk.PortHandler):
        timeout_scale = 1.0  # raised by the driver while retrying

        def setPacketTimeout(self, packet_length):
            self.packet_start_time = self.getCurrentTime()
            t = (packet_length + 20) * 10.0 / self.baudrate + 2 * latency_s + margin_s
            self.packet_timeout = 1000.0 * t * self.timeout_scale

        def getCurrentTime(self):
            return clock.now() * 1000.0

        def readPort(self, length):
            data = self.ser.read(length)
            if data:
                return data
            rest = (self.packet_timeout - self.getTimeSinceStart()) / 1000.0
            due_in = getattr(self.ser, "due_in", None)
            if due_in is not None:  # a direct link: the next byte's due time is known
                # nothing due: wait just past the deadline (the SDK's timeout test is strict)
                past = max(rest, 0.0) + 1e-6
                wait = due_in()
                clock.sleep(past if wait is None else min(past, wait))
                data = self.ser.read(length)
            elif rest > 0:
                try:
                    fd = self.ser.fileno()
                except Exception:  # loop:// and other handlers without a descriptor
                    time.sleep(min(rest, 0.0005))
                else:
                    select.select([fd], [], [], min(rest, 0.005))
                data = self.ser.read(length)
            return data

        def setupPort(self, cflag_baud):
            if self.is_open:
                self.closePort()
            if link is not None:
                link.open()
                self.ser = link
            else:
                self.ser = transport.open_port(self.port_name, self.baudrate, timeout=0, device=device,
                                               source=source)
            self.is_open = True
            self.ser.reset_input_buffer()
            self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
            return True

    ph = TimedPortHandler(name)
    ph.baudrate = baud
    return ph
