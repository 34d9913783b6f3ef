"""The C and Python protocol tables agree; CRC and framing against independent references."""

import binascii
import random
import re
from pathlib import Path

import pytest

from mechhw.firmware import protocol as P

HEADER = Path(P.__file__).with_name("protocol.h")


def header_defines() -> dict[str, int]:
    out = {}
    for m in re.finditer(r"^#define\s+PROTO_(\w+)\s+(0x[0-9A-Fa-f]+|\d+)U?L?\b", HEADER.read_text(), re.M):
        out[m.group(1)] = int(m.group(2), 0)
    return out


def test_every_c_define_has_the_same_python_value():
    defs = header_defines()
    assert len(defs) > 40  # the regex really parsed the header
    for name, value in defs.items():
        assert hasattr(P, name), f"protocol.py lacks {name}"
        assert getattr(P, name) == value, f"{name}: C {value} != Python {getattr(P, name)}"


def test_every_python_constant_is_in_the_header():
    defs = header_defines()
    py = {k for k, v in vars(P).items() if k.isupper() and isinstance(v, int) and not k.startswith("_")}
    assert py - set(defs) == set(), f"only in protocol.py: {sorted(py - set(defs))}"


def test_crc_check_values_from_the_crc_catalogue():
    # CRC-16/CCITT-FALSE (a.k.a. IBM-3740) check value for "123456789" is 0x29B1;
    # with init 0 the same polynomial is CRC-16/XMODEM, check 0x31C3.
    assert P.crc16(b"123456789") == 0x29B1
    assert P.crc16(b"123456789", crc=0) == 0x31C3
    assert P.crc16(b"") == 0xFFFF


def test_crc_matches_binascii_on_random_data():
    rng = random.Random(7)
    for n in (1, 2, 5, 17, 61):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert P.crc16(data) == binascii.crc_hqx(data, 0xFFFF)


def test_frame_layout_byte_by_byte():
    f = P.encode_frame(0x12, bytes((P.CMD_STATUS,)))
    assert len(f) == f[0] == 6
    assert f[1] == 0x12 and f[2] == P.CMD_STATUS and f[-1] == P.SYNC
    crc = binascii.crc_hqx(f[:3], 0xFFFF)
    assert f[3] == crc & 0xFF and f[4] == crc >> 8
    with pytest.raises(ValueError):
        P.encode_frame(0, bytes(60))


def test_decoder_recovers_after_garbage_and_damage():
    good1 = P.encode_frame(1, b"\x03")
    good2 = P.encode_frame(2, b"\x05" + bytes(9))
    bad = bytearray(P.encode_frame(3, b"\x03"))
    bad[2] ^= 0x40
    dec = P.FrameDecoder()
    # garbage puts the decoder into hunting mode until a sync byte
    got = dec.feed(b"\x00\xff\x7e" + good1 + bytes(bad) + good2 + good2[:4])
    assert [s for s, _ in got] == [1, 2]
    assert dec.errors >= 2
    assert dec.feed(good2[4:]) == [(2, good2[2:-3])]  # a frame split across reads is reassembled
    assert dec.feed(P.encode_frame(9, b"\x01")) == [(9, b"\x01")]


def test_decoder_keeps_step_with_a_resent_reply_holding_0x7e():
    # a STATUS reply captured on a lossy link: its clock holds a 0x7E, followed by 0x12, a
    # plausible length. One copy lost a byte; then the firmware sent its cached reply 12 times
    # more. Hunting for 0x7E lands on the one inside every copy; all 12 intact copies count.
    reply = bytes.fromhex("175e00bf0300200300005cc27e120000000036003ffc7e")
    assert P.crc16(reply[:-3]) == reply[-3] | reply[-2] << 8 and reply.count(P.SYNC) == 2
    dec = P.FrameDecoder()
    got = dec.feed(reply[:5] + reply[6:])
    for _ in range(12):
        got += dec.feed(reply)
    assert got == [(0x5E, reply[2:-3])] * 12 and dec.errors == 1


def test_decoder_finds_frames_after_garbage_in_any_split():
    rng = random.Random(11)
    frames = [P.encode_frame(k, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 30)))) for k in range(40)]
    stream = bytearray()
    for f in frames:
        stream += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 5))) + f  # garbage between frames
    dec = P.FrameDecoder()
    got, i = [], 0
    while i < len(stream):
        n = rng.randrange(1, 20)
        got += dec.feed(bytes(stream[i:i + n]))
        i += n
    # every frame is found (garbage can only add frames with a 1-in-65536 CRC match)
    assert [s for s, _ in got] == list(range(40))
    assert [p for _, p in got] == [f[2:-3] for f in frames]


def test_request_layouts():
    q = P.req_queue_step(P.DIR_NEGATIVE, 0x01020304, 0x0506, -2)
    assert q == bytes((P.CMD_QUEUE_STEP, 1, 4, 3, 2, 1, 6, 5, 0xFE, 0xFF))
    assert P.req_queue_steps([(1, 0x01020304, 0x0506, -2), (0, 64, 1, 0)]) == q + bytes((0, 64, 0, 0, 0, 1, 0, 0, 0))
    assert len(P.encode_frame(0, P.req_queue_steps([(0, 64, 1, 0)] * P.SEGMENTS_PER_FRAME))) <= P.MAX_FRAME
    with pytest.raises(ValueError):
        P.req_queue_steps([(0, 64, 1, 0)] * (P.SEGMENTS_PER_FRAME + 1))
    assert P.req_home(0, 1000, 5) == bytes((P.CMD_HOME, 0, 0xE8, 3, 0, 0, 5, 0, 0, 0))
    st = P.parse_status(bytes((0x05, 40)) + (-3).to_bytes(4, "little", signed=True) + (7).to_bytes(4, "little")
                        + bytes((1, 0, 2, 0, 3, 0)))
    assert st.position == -3 and st.clock == 7 and st.missed == 1 and st.rx_errors == 3
    assert st.flag_names() == ("enabled", "homed")
