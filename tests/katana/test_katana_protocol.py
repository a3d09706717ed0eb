"""The KNI protocol byte for byte: CRC, the worked frames of KATANA.md, every reply's
decoding, and the transport's checks against corrupted replies."""

from __future__ import annotations

import struct

import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from hardware.katana import protocol as p
from hardware.katana.crc import crc16_arc
from hardware.katana.errors import BadCrc, BadEcho, DeviceTimeout, ShortReply
from hardware.katana.transport import Transport


def test_crc_check_value() -> None:
    assert crc16_arc(b"123456789") == 0xBB3D
    assert crc16_arc(b"") == 0


@given(st.binary(max_size=64))
def test_crc_matches_bitwise_definition(data: bytes) -> None:
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    assert crc16_arc(data) == crc


@pytest.mark.parametrize(
    ("request_", "frame"),
    [
        (p.get_firmware(), "01 18 01 42 31 80"),
        (p.motor_state(1), "01 18 02 44 01 C0 F2"),
        (p.positions(), "01 18 03 4E 03 00 E7 60"),
    ],
)
def test_worked_frames(request_: p.Request, frame: str) -> None:
    assert p.frame(request_.payload) == bytes.fromhex(frame)


def test_request_payloads() -> None:
    assert p.flags().payload == b"N\x01\x00"
    assert p.sensors().payload == b"E\x0f"
    assert p.set_motor(3, p.MOTOR_ON, -1234).payload == b"C\x03\x18" + struct.pack(">h", -1234)
    assert p.set_motor(2, p.MOTOR_FREEZE, 5, actual=True).payload[1] == 130
    assert p.set_motor(0, p.MOTOR_CALIBRATE, 32000).payload == b"C\x00\x04\x7d\x00"
    seg = p.Segment(100, 50, 10, 64, -1024, 32767)
    assert p.poly_segment(4, seg).payload == b"G\x04" + struct.pack(
        ">6h", 100, 50, 10, 64, -1024, 32767
    )
    assert p.start_segments(1, 1).payload == b"\xc7\x01\x01"
    h = p.trajectory_segment([seg] * 6, p.MORE_HOLD, 3).payload
    assert len(h) == 75 and h[0] == ord("H") and h[-2:] == b"\x02\x03"
    assert h[1:13] == struct.pack(">6h", 50, 100, 10, 64, -1024, 32767)
    assert p.crash_limits(2, True).payload == b"A\x02\x01"
    assert p.parameters(1, 3, 1, 2, 3).payload == b"S\x01\x03\x01\x02\x03"
    assert p.error_text().payload == b"\x00\x00\x00\xc1"


@pytest.mark.parametrize(
    "bad",
    [
        lambda: p.set_motor(7, 8, 0),
        lambda: p.set_motor(1, 8, 40000),
        lambda: p.motor_state(0),
        lambda: p.trajectory_segment([], 0),
    ],
)
def test_requests_reject_bad_fields(bad) -> None:
    with pytest.raises(ValueError):
        bad()


def _decode(request: p.Request, payload: bytes):
    return request.decode(p.check_reply(p.reply_frame(payload), request))


def test_decode_every_reply() -> None:
    assert str(_decode(p.get_firmware(), b"b\x03\x08")) == "3.8"
    assert _decode(p.ping(), b"z") == p.Echo()
    assert _decode(p.identify(), b"y" + b"Katana".ljust(83, b"\0")).text == "Katana"
    assert _decode(p.set_motor(1, 24, 0), b"c\x01\x01") == p.Ack(True, b"\x01")
    assert _decode(p.set_motor(1, 24, 0), b"c\x00\x01").ok is False
    st_ = _decode(p.motor_state(2), b"d\x01\x10" + struct.pack(">hhb", -31000, -180, -5))
    assert st_ == p.MotorState(2, True, 16, -31000, -180, -5)
    enc = (31000, -31000, 0, -1, 12345, -16768)
    assert _decode(p.positions(), b"n" + struct.pack(">6h", *enc)) == enc
    assert _decode(p.flags(), b"n" + bytes((8, 16, 40, 88, 4, 152)) + bytes(6)) == (
        8,
        16,
        40,
        88,
        4,
        152,
    )
    assert _decode(p.sensors(), b"e\x01" + bytes(range(16))).values == tuple(range(16))
    assert _decode(p.poly_segment(1, p.Segment(0, 1, 0, 0, 0, 0)), b"g\x01").ok
    assert _decode(p.start_segments(), b"\xe7\x01").ok
    assert _decode(p.trajectory_segment([p.Segment(0, 1, 0, 0, 0, 0)] * 6, 1), b"h\x01\x00").ok
    assert _decode(p.crash_limits(1, False), b"a\x01").ok
    assert _decode(p.parameters(1, 240), b"s\x01\x02\x03\x04\x05").values == b"\x01\x02\x03\x04\x05"
    err = _decode(p.error_text(), p.encode_error_text(ord("C"), -10, 3, "axis collision"))
    assert err == p.ErrorText(ord("C"), -10, 3, "axis collision")


def test_reply_checks_name_the_problem() -> None:
    req = p.positions()
    good = p.reply_frame(b"n" + bytes(12))
    with pytest.raises(ShortReply):
        p.check_reply(good[:-1], req)
    with pytest.raises(BadCrc):
        p.check_reply(good[:-1] + bytes((good[-1] ^ 1,)), req)
    with pytest.raises(BadEcho):
        p.check_reply(p.reply_frame(b"d" + bytes(12)), req)


def test_segment_polynomial_units() -> None:
    seg = p.Segment(target=1000, duration=100, p0=0, p1=64 * 5, p2=1024 * 1, p3=32768 * -1 // 100)
    assert seg.position(0) == 0
    assert seg.position(10) == pytest.approx(50 + 100 - 1000 / 100 * 1.0 + 0.0, abs=1)
    assert seg.position(1e9) == seg.position(100)


def test_transport_over_loop_names_timeouts_and_short_replies() -> None:
    # loop:// echoes the 8-byte request frame back: shorter than the 15-byte reply
    port = serial.serial_for_url("loop://", timeout=0.05)
    link = Transport(port)
    with pytest.raises(ShortReply, match="8 of 15 bytes.*after 3 tries"):
        link.exchange(p.positions())
    assert link.stats.retries == 2
    silent = Transport(serial.serial_for_url("loop://", timeout=0.05))
    silent._port.write = lambda data: len(data)  # type: ignore[method-assign]
    with pytest.raises(DeviceTimeout):
        silent.exchange(p.ping())


REQUESTS = [
    p.get_firmware(),
    p.ping(),
    p.identify(),
    p.set_motor(1, 24, 0),
    p.motor_state(1),
    p.positions(),
    p.flags(),
    p.sensors(),
    p.start_segments(),
    p.crash_limits(1, True),
    p.parameters(1, 240),
    p.error_text(),
    p.poly_segment(1, p.Segment(0, 1, 0, 0, 0, 0)),
]


@given(st.sampled_from(REQUESTS), st.binary(max_size=90))
def test_any_reply_bytes_decode_or_raise_a_link_error(request_: p.Request, raw: bytes) -> None:
    try:
        payload = p.check_reply(raw, request_)
    except (ShortReply, BadCrc, BadEcho):
        return
    request_.decode(payload)


@given(st.sampled_from(REQUESTS), st.binary(min_size=90, max_size=90))
def test_every_well_framed_reply_decodes(request_: p.Request, body: bytes) -> None:
    payload = bytes((request_.echo,)) + body[: request_.reply_len - 1]
    request_.decode(p.check_reply(p.reply_frame(payload), request_))
