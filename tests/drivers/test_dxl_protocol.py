"""Protocol 2.0 codec against published packets (ROBOTIS e-Manual examples)."""

import pytest

from mechhw.drivers.dynamixel import protocol as P

# (id, instruction, params) -> full packet, as printed in the e-Manual's Protocol 2.0 page
GOLDEN = [
    # PING ID 1
    (1, P.PING, b"", "FF FF FD 00 01 03 00 01 19 4E"),
    # READ ID 1, Present Position (132), 4 bytes
    (1, P.READ, bytes([0x84, 0x00, 0x04, 0x00]), "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15"),
    # WRITE ID 1, Goal Position (116) = 512
    (1, P.WRITE, bytes([0x74, 0x00, 0x00, 0x02, 0x00, 0x00]), "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89"),
    # REBOOT ID 1
    (1, P.REBOOT, b"", "FF FF FD 00 01 03 00 08 2F 4E"),
    # PING broadcast
    (0xFE, P.PING, b"", "FF FF FD 00 FE 03 00 01 31 42"),
]


@pytest.mark.parametrize("dxl_id,inst,params,expected", GOLDEN)
def test_instruction_packets_match_emanual(dxl_id, inst, params, expected):
    assert P.build(dxl_id, inst, params) == bytes.fromhex(expected)


def test_crc_of_ping_is_19_4e():
    assert P.crc16(bytes.fromhex("FF FF FD 00 01 03 00 01")) == 0x4E19


def test_status_packets_match_emanual():
    # READ reply: Present Position 166, and an empty WRITE reply
    assert P.build_status(1, 0, bytes([0xA6, 0, 0, 0])) == bytes.fromhex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")
    assert P.build_status(1, 0) == bytes.fromhex("FF FF FD 00 01 04 00 55 00 A1 0C")


def test_crc_matches_the_sdk_table():
    """Our bitwise CRC against the 256-entry table dynamixel-sdk ships (independent code)."""
    sdk = pytest.importorskip("dynamixel_sdk")
    ph = sdk.Protocol2PacketHandler()
    data = bytes(range(256)) * 3
    assert P.crc16(data) == ph.updateCRC(0, list(data), len(data))


def test_stuffing_inserts_fd_after_header_pattern():
    body = bytes([0x03, 0xFF, 0xFF, 0xFD, 0x10])
    assert P.stuff(body) == bytes([0x03, 0xFF, 0xFF, 0xFD, 0xFD, 0x10])
    pkt = P.build(1, P.WRITE, bytes([0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]))
    # LEN counts the inserted byte: INST + 6 params + 1 stuffing + CRC 2 = 10
    assert pkt[5] | pkt[6] << 8 == 10
    assert pkt.count(b"\xff\xff\xfd\xfd") == 1


def test_stuffing_matches_the_sdk():
    sdk = pytest.importorskip("dynamixel_sdk")
    ph = sdk.Protocol2PacketHandler()
    params = [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD, 0x01]
    tx = [0] * 7 + [P.WRITE] + params + [0, 0]
    n = len(params) + 3
    tx[5], tx[6] = n & 0xFF, n >> 8
    stuffed = ph.addStuffing(tx)
    ours = P.build(1, P.WRITE, bytes(params))
    assert bytes(stuffed[7:-2]) == ours[7:-2]
    assert stuffed[5] == ours[5]


@pytest.mark.parametrize("seed", range(20))
def test_stuff_unstuff_round_trip(seed):
    import random

    rng = random.Random(seed)
    alphabet = [0xFF, 0xFD, 0x00, 0x55, rng.randrange(256)]
    body = bytes(rng.choice(alphabet) for _ in range(rng.randrange(1, 80)))
    s = P.stuff(body)
    assert P.unstuff(s) == body
    assert b"\xff\xff\xfd" not in s.replace(b"\xff\xff\xfd\xfd", b"")
    pkt = P.decode(P.build(7, P.WRITE, body))
    assert pkt.crc_ok and pkt.dxl_id == 7 and pkt.params == body


def test_deframer_resyncs_on_garbage_and_flags_bad_crc():
    good = P.build(1, P.PING)
    bad = bytearray(P.build(2, P.READ, bytes([0x84, 0, 4, 0])))
    bad[-1] ^= 0xFF
    stream = b"\x00\xff\x12" + good + bytes(bad) + good[:5]
    d = P.Deframer()
    pkts = d.feed(stream)
    assert [(p.dxl_id, p.inst, p.crc_ok) for p in pkts] == [(1, P.PING, True), (2, P.READ, False)]
    pkts = d.feed(good[5:])
    assert len(pkts) == 1 and pkts[0].crc_ok
