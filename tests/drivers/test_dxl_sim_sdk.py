"""The unmodified dynamixel-sdk talking to the simulated servos over a pty.

The servos are served by `mechhw sim dxl` in its own process, as users run it: the SDK
busy-polls its port, and a simulator thread in this process would wait for the GIL. Two
tests that need a bus of their own and time nothing use the in-process direct link on a
simulated clock instead (the SDK's unmodified PacketHandler, mechhw's PortHandler).

The server runs on the wall clock in its own process, so real time cannot be avoided here:
the few short sleeps give its physics at least that much time before a check (a busy host
only lengthens them, and no check depends on an upper bound); a reply that came too late
for the SDK's timeout is waited for on the port (``drain_late_reply``) before the retry,
and those waits and the number of retries scale with the machine's load (``load_factor``).
"""

import math
import select
import time

import pytest

sdk = pytest.importorskip("dynamixel_sdk")

from mechhw.drivers.base import VirtualClock  # noqa: E402
from mechhw.drivers.dynamixel import protocol as P  # noqa: E402
from mechhw.drivers.dynamixel.port import make_port_handler  # noqa: E402
from mechhw.drivers.sim.dxl_server import direct_sim  # noqa: E402
from mechhw.drivers.sim.servo import HW_VOLTAGE  # noqa: E402
from tests.fakes.dxl_process import DxlSimProcess  # noqa: E402
from tests.fakes.load import load_factor  # noqa: E402

OK = sdk.COMM_SUCCESS


class RetryingPacketHandler:
    """The SDK's PacketHandler, but idempotent reads/writes retried after a lost reply.

    This machine is shared and loaded: a thread can be descheduled past the SDK's 34 ms
    timeout now and then. Retrying an idempotent transaction keeps these tests about
    protocol behaviour; every reply that does arrive is still checked exactly.
    """

    RETRY = ("read", "write1", "write2", "write4", "ping", "writeTxRx", "regWriteTxRx", "reboot", "factoryReset")

    def __init__(self):
        self._ph = sdk.PacketHandler(2.0)
        self.once = self._ph  # no retry: for a call whose expected result is a timeout

    def __getattr__(self, name):
        fn = getattr(self._ph, name)
        if not name.startswith(self.RETRY) or name.endswith("TxOnly"):
            return fn

        def call(*args):
            for _ in range(math.ceil(4 * load_factor())):
                out = fn(*args)
                result = out[1] if name.startswith(("read", "ping")) else out[0]
                if result not in (sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT):
                    return out
                drain_late_reply(args[0])
            return out

        return call


def group_txrx(group, port):
    """A group read's txRxPacket, retried like RetryingPacketHandler's idempotent calls."""
    for _ in range(math.ceil(4 * load_factor())):
        result = group.txRxPacket()
        if result not in (sdk.COMM_RX_TIMEOUT, sdk.COMM_RX_CORRUPT):
            return result
        drain_late_reply(port)
    return result


def drain_late_reply(port):
    """After a timed-out request: wait for its late reply and drop it, so that the retry's
    reply is the next one read (a late reply read in its place is a stale packet, which the
    SDK's readers would take for the answer).

    The server answers every request these retries make, so the reply does come: this waits
    on the port's descriptor for its first byte (up to 2 s x the load), then reads on until
    the line has been quiet for 10 ms x the load.
    """
    fd = port.ser.fileno()
    wait = 2.0 * load_factor()
    while select.select([fd], [], [], wait)[0]:
        port.ser.read(max(1, port.ser.in_waiting))
        wait = 0.01 * load_factor()
    port.clearPort()


def open_port(path):
    port = sdk.PortHandler(path)
    assert port.openPort()
    assert port.setBaudRate(1_000_000)
    return port


@pytest.fixture(scope="module")
def server():
    srv = DxlSimProcess("--id", "1", "--id", "2")
    yield srv
    assert srv.close() == 0, srv.stderr


@pytest.fixture
def bus(server):
    """XM430s with IDs 1 and 2 at 1 Mbps, every item at its factory value."""
    port = open_port(server.port)
    ph = RetryingPacketHandler()
    assert ph.write1ByteTxOnly(port, P.BROADCAST_ID, 68, 2) == OK  # Status Return Level: answer all
    assert ph.write1ByteTxOnly(port, P.BROADCAST_ID, 64, 0) == OK  # torque off: EEPROM writable
    for dxl_id in (1, 2):
        assert ph.factoryReset(port, dxl_id, 0x02) == (OK, 0)  # all but ID and baud
    yield server, port, ph
    port.closePort()


def direct_port(model, ids):
    """A PortHandler on an in-process bus of its own, driver and servos in simulated time."""
    link = direct_sim(model, ids=ids, clock=VirtualClock())
    port = make_port_handler(sdk, "sim", 1_000_000, 0.0, 0.002, clock=link.clock, link=link)
    assert port.openPort()
    return link, port


@pytest.fixture
def own_bus():
    """Like ``bus`` on a bus of its own, for a test that leaves it unusable."""
    link, port = direct_port("XM430-W350", (1, 2))
    yield link, port, sdk.PacketHandler(2.0)
    port.closePort()


def test_ping_returns_model_number(bus):
    srv, port, ph = bus
    assert ph.ping(port, 1) == (1020, OK, 0)
    assert ph.ping(port, 2)[:2] == (1020, OK)
    assert ph.once.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT


def test_xl430_model_number():
    link, port = direct_port("XL430-W250", (5,))
    assert sdk.PacketHandler(2.0).ping(port, 5) == (1060, OK, 0)
    port.closePort()


def test_read_write_items(bus):
    srv, port, ph = bus
    assert ph.read1ByteTxRx(port, 1, 9) == (250, OK, 0)  # Return Delay Time default
    assert ph.write1ByteTxRx(port, 1, 9, 0) == (OK, 0)
    assert ph.read1ByteTxRx(port, 1, 9) == (0, OK, 0)
    assert ph.write4ByteTxRx(port, 1, 112, 1234) == (OK, 0)  # Profile Velocity (RAM)
    assert ph.read4ByteTxRx(port, 1, 112) == (1234, OK, 0)
    assert ph.read2ByteTxRx(port, 1, 0) == (1020, OK, 0)


def test_eeprom_write_with_torque_on_is_access_error(bus):
    srv, port, ph = bus
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (OK, P.ERR_ACCESS)
    assert ph.read1ByteTxRx(port, 1, 11)[0] == 3  # unchanged (position mode default)
    assert ph.write1ByteTxRx(port, 1, 64, 0) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (OK, 0)


def test_read_only_and_range_errors(bus):
    srv, port, ph = bus
    assert ph.write2ByteTxRx(port, 1, 0, 7)[1] == P.ERR_ACCESS  # Model Number is R
    assert ph.write1ByteTxRx(port, 1, 11, 2)[1] == P.ERR_DATA_RANGE  # no mode 2
    assert ph.write1ByteTxRx(port, 1, 7, 253)[1] == P.ERR_DATA_RANGE  # ID 253
    assert ph.write1ByteTxRx(port, 1, 21, 0)[1] == P.ERR_DATA_LENGTH  # middle of Homing Offset
    assert ph.write1ByteTxRx(port, 1, 14, 0)[1] == P.ERR_ACCESS  # no item at 14
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (OK, 0)
    assert ph.write4ByteTxRx(port, 1, 104, 201)[1] == P.ERR_DATA_LIMIT  # Velocity Limit is 200
    assert ph.write2ByteTxRx(port, 1, 104, 5)[1] == P.ERR_DATA_LENGTH  # half of Goal Velocity


def test_sync_write_and_sync_read(bus):
    srv, port, ph = bus
    w = sdk.GroupSyncWrite(port, ph, 112, 4)
    w.addParam(1, list((111).to_bytes(4, "little")))
    w.addParam(2, list((222).to_bytes(4, "little")))
    assert w.txPacket() == OK
    r = sdk.GroupSyncRead(port, ph, 112, 4)
    r.addParam(1)
    r.addParam(2)
    assert group_txrx(r, port) == OK
    assert (r.getData(1, 112, 4), r.getData(2, 112, 4)) == (111, 222)


def test_bulk_read_different_items(bus):
    srv, port, ph = bus
    b = sdk.GroupBulkRead(port, ph)
    assert b.addParam(1, 0, 2)
    assert b.addParam(2, 9, 1)
    assert group_txrx(b, port) == OK
    assert b.getData(1, 0, 2) == 1020
    assert b.getData(2, 9, 1) == 250


def test_bulk_write(bus):
    srv, port, ph = bus
    b = sdk.GroupBulkWrite(port, ph)
    b.addParam(1, 65, 1, [1])
    b.addParam(2, 112, 4, list((77).to_bytes(4, "little")))
    assert b.txPacket() == OK
    assert ph.read1ByteTxRx(port, 1, 65)[0] == 1
    assert ph.read4ByteTxRx(port, 2, 112)[0] == 77


def test_reg_write_then_action(bus):
    srv, port, ph = bus
    assert ph.regWriteTxRx(port, 1, 112, 4, list((500).to_bytes(4, "little"))) == (OK, 0)
    assert ph.read1ByteTxRx(port, 1, 69)[0] == 1  # Registered Instruction
    assert ph.read4ByteTxRx(port, 1, 112)[0] == 0  # not applied yet
    assert ph.action(port, 1) == OK
    time.sleep(0.01)
    assert ph.read4ByteTxRx(port, 1, 112)[0] == 500
    assert ph.read1ByteTxRx(port, 1, 69)[0] == 0


def test_action_without_reg_write_is_instruction_error(bus):
    srv, port, ph = bus
    raw = P.build(1, P.ACTION)
    port.clearPort()
    port.writePort(raw)
    port.setPacketTimeout(11)
    pkt, result = ph.rxPacket(port, False)
    assert result == OK and pkt[8] == P.ERR_INSTRUCTION


def test_reboot_clears_hardware_error(bus):
    """A supply outside Min/Max Voltage Limit (made a shutdown cause) latches until REBOOT."""
    srv, port, ph = bus
    assert ph.write1ByteTxRx(port, 1, 11, 1) == (OK, 0)
    assert ph.write1ByteTxRx(port, 1, 63, 0x35) == (OK, 0)  # Shutdown: the default 0x34 + input voltage
    assert ph.write2ByteTxRx(port, 1, 32, 100) == (OK, 0)  # Max Voltage Limit 10.0 V < the 12 V supply
    time.sleep(0.01)  # a few physics steps see it
    value, result, err = ph.read1ByteTxRx(port, 1, 70)
    assert result == OK and value == HW_VOLTAGE and err & P.ERR_ALERT
    assert ph.write1ByteTxRx(port, 1, 64, 1)[0] == OK
    assert ph.read1ByteTxRx(port, 1, 64)[0] == 0  # cannot enable torque without REBOOT
    assert ph.write2ByteTxRx(port, 1, 32, 160)[0] == OK  # the limit fixed: the error stays latched
    time.sleep(0.01)
    value, result, err = ph.read1ByteTxRx(port, 1, 70)
    assert result == OK and value == HW_VOLTAGE and err & P.ERR_ALERT
    assert ph.reboot(port, 1)[0] == OK
    value, result, err = ph.read1ByteTxRx(port, 1, 70)
    assert (value, result, err) == (0, OK, 0)
    assert ph.read1ByteTxRx(port, 1, 11)[0] == 1  # EEPROM kept across reboot
    assert ph.read1ByteTxRx(port, 1, 63)[0] == 0x35
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (OK, 0)
    assert ph.read1ByteTxRx(port, 1, 64)[0] == 1


def test_factory_reset_except_id_and_baud(own_bus):
    link, port, ph = own_bus  # answered at once, on the link's own clock
    assert ph.write1ByteTxRx(port, 2, 9, 0) == (OK, 0)
    assert ph.write4ByteTxRx(port, 2, 44, 100) == (OK, 0)
    assert ph.factoryReset(port, 2, 0x02) == (OK, 0)
    assert ph.read1ByteTxRx(port, 2, 9)[0] == 250
    assert ph.read4ByteTxRx(port, 2, 44)[0] == 200
    # a full reset returns the servo to ID 1 at 57600 baud: it no longer answers here
    assert ph.factoryReset(port, 2, 0xFF) == (OK, 0)
    assert ph.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT


def test_bad_crc_gets_crc_error_and_unknown_instruction(bus):
    srv, port, ph = bus
    raw = bytearray(P.build(1, P.READ, bytes([0x84, 0, 4, 0])))
    raw[-1] ^= 0x55
    port.clearPort()
    port.writePort(bytes(raw))
    port.setPacketTimeout(11)
    pkt, result = ph.rxPacket(port, False)
    assert result == OK and pkt[8] == P.ERR_CRC
    port.clearPort()
    port.writePort(P.build(1, 0x77))
    port.setPacketTimeout(11)
    pkt, result = ph.rxPacket(port, False)
    assert result == OK and pkt[8] == P.ERR_INSTRUCTION


def test_broadcast_write_gets_no_status_but_applies(bus):
    srv, port, ph = bus
    assert ph.write1ByteTxRx(port, P.BROADCAST_ID, 65, 1) == (OK, 0)
    time.sleep(0.01)
    assert port.getBytesAvailable() == 0
    assert ph.read1ByteTxRx(port, 1, 65)[0] == 1 and ph.read1ByteTxRx(port, 2, 65)[0] == 1


def test_broadcast_ping_lists_all_servos(bus):
    srv, port, ph = bus
    found, result = ph.broadcastPing(port)
    assert result == OK and sorted(found) == [1, 2] and found[1][0] == 1020


def test_status_return_level_zero_answers_ping_only(bus):
    srv, port, ph = bus
    assert ph.write1ByteTxOnly(port, 1, 68, 0) == OK
    time.sleep(0.005)
    assert ph.once.read1ByteTxRx(port, 1, 68)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.ping(port, 1)[1] == OK


def test_reply_waits_for_wire_time_and_return_delay(bus):
    """At 1 Mbps a 4-byte read is 14 + 15 bytes on the wire; Return Delay 250 adds 500 µs.

    Servo 1 keeps the default Return Delay Time 250 (500 µs), servo 2 gets 0; reads of the
    two alternate, so both see the same host load, and load only ever adds time: the
    minimum of each is its wire time plus the fixed pty round trip.
    """
    srv, port, ph = bus
    assert ph.write1ByteTxRx(port, 2, 9, 0) == (OK, 0)
    best = {1: math.inf, 2: math.inf}
    for _ in range(100):
        for dxl_id in (1, 2):
            t = time.perf_counter()
            assert ph.read4ByteTxRx(port, dxl_id, 132)[1] == OK
            best[dxl_id] = min(best[dxl_id], time.perf_counter() - t)
    slow, fast = best[1], best[2]
    assert fast >= 29 * 10 / 1e6
    assert slow - fast == pytest.approx(500e-6, abs=350e-6)
