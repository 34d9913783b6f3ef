"""drivers.transport: one place turns a port string into a serial object; socket:// on localhost."""

import socket
import threading
import time

import pytest
import serial

from mechhw.drivers import transport
from mechhw.drivers.base import DeviceConfig
from mechhw.errors import PortLost
from tests.fakes.load import load_factor

WAIT_S = 5.0  # idle bound on a wait for bytes, scaled by the machine's load where used


class ByteServer:
    """A TCP server on localhost that records what it receives and sends what it is told."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.received = bytearray()
        self._got = threading.Condition()
        self.conn = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        self.conn, _ = self.server.accept()
        self._ready.set()
        while True:
            data = self.conn.recv(4096)
            if not data:
                return
            with self._got:
                self.received += data
                self._got.notify_all()

    def wait_received(self, n: int) -> bytes:
        """What has arrived once ``n`` bytes are in (woken by the receiving thread, no polling),
        or after WAIT_S x the load."""
        with self._got:
            self._got.wait_for(lambda: len(self.received) >= n, WAIT_S * load_factor())
            return bytes(self.received)

    def send(self, data: bytes):
        assert self._ready.wait(WAIT_S * load_factor())
        self.conn.sendall(data)

    def close(self):
        if self.conn is not None:
            self.conn.close()
        self.server.close()


def read_exactly(port, n):
    """``n`` bytes from ``port`` (each read blocks up to the port's own timeout), or what came
    within WAIT_S x the load."""
    out = bytearray()
    deadline = time.monotonic() + WAIT_S * load_factor()
    while len(out) < n and time.monotonic() < deadline:
        out += port.read(n - len(out))
    return bytes(out)


def test_loop_url_gives_a_serial_object_that_echoes():
    p = transport.open_port("loop://", 115200, timeout=0.01)
    try:
        assert isinstance(p, serial.SerialBase)
        p.write(bytes(range(256)))
        assert read_exactly(p, 256) == bytes(range(256))
    finally:
        p.close()


def test_socket_url_reaches_a_server_on_localhost_both_ways():
    srv = ByteServer()
    p = transport.open_port(f"socket://127.0.0.1:{srv.port}", 1_000_000, timeout=0.01)
    try:
        msg = b"\xff\xff\xfd\x00\x01\x03\x00\x01\x19\x4e"  # a Dynamixel PING frame
        p.write(msg)
        assert srv.wait_received(len(msg)) == msg
        srv.send(b"\x00\x01\x02reply")
        assert read_exactly(p, 8) == b"\x00\x01\x02reply"
        assert p.fileno() >= 0  # select() works on it, as on a tty
    finally:
        p.close()
        srv.close()


def test_unreachable_or_missing_port_is_port_lost_naming_the_field():
    with socket.create_server(("127.0.0.1", 0)) as s:
        free = s.getsockname()[1]  # closed again below: nobody listens there
    with pytest.raises(PortLost, match=r"^dev: cannot open socket://127\.0\.0\.1:\d+ \(dev\.toml: port\)"):
        transport.open_port(f"socket://127.0.0.1:{free}", 115200, 0.01, device="dev", source="dev.toml")
    with pytest.raises(PortLost, match=r"dev\.toml: port"):
        transport.open_port("/dev/does-not-exist", 115200, 0.01, device="dev", source="dev.toml")
    with pytest.raises(ValueError, match="sim"):
        transport.open_port("sim", 115200, 0.01)
    assert transport.is_sim("sim") and not transport.is_sim("/dev/ttyUSB0")
    assert transport.is_url("socket://h:1") and not transport.is_url("/dev/ttyUSB0")


def test_dynamixel_driver_over_socket_to_the_simulated_servo():
    pytest.importorskip("dynamixel_sdk")
    from mechhw.drivers.dynamixel import DynamixelDriver
    from mechhw.drivers.sim.dxl_server import start_sim
    from tests.fakes.tcp_bridge import TcpBridge

    with start_sim("XM430-W350", ids=(1,)) as srv, TcpBridge(srv.port) as bridge:
        cfg = DeviceConfig(name="tcp-xm430", kind="dynamixel", port=bridge.url, baud=1_000_000, max_rpm=40.0,
                           options={"id": 1, "retries": 5, "timeout_margin_ms": 20 * load_factor()})
        with DynamixelDriver(cfg) as d:
            servo = srv.servos[0]
            d.move_to(0.25, 0.5)
            tel = d.telemetry()
            assert tel.phase == pytest.approx(0.25, abs=1.0 / 360)
            # the reading is the servo's own register, exactly, through TCP
            assert tel.phase == d._crank_phase(servo.get("Present Position"))
        assert bridge.clients == 1 and bridge.bytes_up > 0 and bridge.bytes_down > 0
        assert servo.get("Torque Enable") == 0  # closed: unpowered


def test_stepper_driver_over_socket_to_the_firmware_under_simavr():
    from mechhw.drivers.sim.stepper_sim import StepperSim
    from mechhw.drivers.stepper import StepperDriver
    from mechhw.jobs.drive import move_profile
    from tests.fakes.stepper_fixtures import require_toolchain
    from tests.fakes.tcp_bridge import TcpBridge

    require_toolchain()
    with StepperSim() as sim, TcpBridge(sim.port) as bridge:
        cfg = DeviceConfig(name="tcp-stepper", kind="stepper", port=bridge.url, baud=250000, max_rpm=120.0,
                           max_accel=4.0, telemetry_hz=50.0, options={"index": False, "watchdog_ms": 2000})
        with StepperDriver(cfg, move_profile=move_profile) as d:
            d.enable()
            d.home()  # no index: here is zero
            d.move_to(0.5)
            assert d.telemetry().extra["position_steps"] == sim.stats()["position"] == 1600
        assert sim.stats()["enabled"] is False
