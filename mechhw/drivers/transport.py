"""The port string of a device file -> an open serial object, in one place.

Port strings:

* ``"sim"``: the bundled simulator of the device kind. The driver starts it first and
  passes its pty path here (``open_port`` itself never sees ``"sim"``);
* a device path (``/dev/ttyUSB0``, ``/dev/pts/7``, ``COM3``);
* any pyserial URL: ``socket://host:port`` (a simulator or a remote adapter over TCP),
  ``rfc2217://host:port``, ``loop://`` (a loopback, for tests).

Every form gives the same pyserial object, so the code above the port is identical.
"""

from __future__ import annotations

from mechhw.errors import MissingExtra, PortLost

SIM = "sim"


def is_sim(port: str) -> bool:
    """True when the port string asks for the bundled simulator."""
    return port == SIM


def is_url(port: str) -> bool:
    """True for a pyserial URL (``scheme://...``) rather than a device path."""
    return "://" in port


def open_port(port: str, baud: int, timeout: float | None, device: str = "port", source: str = "<config>"):
    """Open ``port`` (a device path or a pyserial URL) at ``baud``; read ``timeout`` in s.

    Raises PortLost naming the device and the device file's ``port`` field when it cannot
    be opened, MissingExtra when pyserial is not installed.
    """
    if is_sim(port):
        raise ValueError('open_port: start the simulator first and pass its pty path, not "sim"')
    try:
        import serial
    except ImportError as e:  # pragma: no cover - pyserial comes with the hw extra
        raise MissingExtra("serial", "hw") from e
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=timeout)
    except Exception as e:  # SerialException, ValueError (bad URL), OSError
        raise PortLost(device, f"cannot open {port} ({source}: port): {e}") from e

