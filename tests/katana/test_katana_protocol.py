"""The KNI protocol byte for byte: CRC, the worked frames of docs/katana.md, every reply's
decoding (with its content), fuzzing that reaches the decoders (random payloads framed
with a valid CRC), the transport's checks against corrupted and missing replies, and
firmware error frames of 3 bytes (the real one) and 5 bytes, answered once, never
recursively, from a device scripted on a real pty."""

from __future__ import annotations

import os
import pty
import struct
import threading
import time
import tty

import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from hardware.katana import protocol as p
from hardware.katana.arm import Katana
from hardware.katana.crc import crc16_arc
from hardware.katana.errors import BadCrc, BadEcho, DeviceTimeout, FirmwareError, ShortReply
from hardware.katana.transport import Transport


def test_crc_check_value() -> None:
    assert crc16_arc(b"123456789") == 0xBB3D
    assert crc16_arc(b"") == 0


@given(st.binary(max_size=64))
def test_crc_matches_bitwise_definition(data: bytes) -> None:
    assert crc16_arc(data) == crc_by_hand(data)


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
    # the error text built by hand: 193, command, signed code, axis, 51 bytes of ASCII
    text = bytes((193, ord("C"), 0xF6, 3)) + b"axis collision".ljust(51, b"\0")
    assert _decode(p.error_text(), text) == p.ErrorText(ord("C"), -10, 3, "axis collision")


def test_reply_checks_name_the_problem() -> None:
    req = p.positions()
    good = p.reply_frame(b"n" + bytes(12))
    with pytest.raises(ShortReply, match="14 of 15 bytes"):
        p.check_reply(good[:-1], req)
    with pytest.raises(BadCrc, match="does not match its payload"):
        p.check_reply(good[:-1] + bytes((good[-1] ^ 1,)), req)
    with pytest.raises(BadEcho, match="starts with 0x64, expected 0x6e"):
        p.check_reply(p.reply_frame(b"d" + bytes(12)), req)


def test_reply_frame_is_payload_then_big_endian_crc() -> None:
    assert p.reply_frame(b"z") == b"z" + crc_by_hand(b"z").to_bytes(2, "big")
    assert p.frame(b"123456789")[-2:] == bytes.fromhex("BB3D")


def test_segment_polynomial_units() -> None:
    # p1 = 64·v, p2 = 1024·a, p3 = 32768·j: position(t) = v·t + a·t² + j·t³ (t in 10 ms)
    seg = p.Segment(target=1000, duration=100, p0=7, p1=64 * 5, p2=1024 * 1, p3=-32768 // 100)
    assert seg.position(0) == 7
    assert seg.position(10) == pytest.approx(7 + 5 * 10 + 1 * 100 - 328 * 1000 / 32768)
    assert seg.position(1e9) == seg.position(100)
    assert seg.coefficients() == struct.pack(">4h", 7, 320, 1024, -328)


def test_transport_over_loop_names_short_replies() -> None:
    # loop:// echoes the 8-byte request frame back: shorter than the 15-byte reply
    link = Transport(serial.serial_for_url("loop://", timeout=0.05))
    with pytest.raises(ShortReply, match="8 of 15 bytes.*after 3 tries"):
        link.exchange(p.positions())
    assert link.stats.retries == 2 and link.stats.failures == 1


def test_transport_names_a_silent_device() -> None:
    master, slave = pty.openpty()  # nobody answers on the other side
    try:
        with Transport.open(os.ttyname(slave), timeout=0.05) as link:
            with pytest.raises(DeviceTimeout, match="no reply to 'Z' within 0.05 s"):
                link.exchange(p.ping())
            assert link.stats.retries == 2
    finally:
        os.close(master)
        os.close(slave)


def test_segment_uploads_are_sent_once_reads_and_targets_are_retried() -> None:
    assert not p.poly_segment(1, p.Segment(0, 1, 0, 0, 0, 0)).idempotent
    assert not p.start_segments().idempotent
    assert not p.trajectory_segment([p.Segment(0, 1, 0, 0, 0, 0)] * 6, 1).idempotent
    assert p.set_motor(1, p.MOTOR_FREEZE, 0).idempotent and p.positions().idempotent


def crc_by_hand(data: bytes) -> int:
    """CRC-16/ARC bit by bit (reflected 0x8005 = 0xA001, init 0), independent of the driver."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def expected(request_: p.Request, payload: bytes):
    """The decoded reply, written out from the reply layouts of docs/katana.md."""
    c = payload[0]
    if c == ord("b"):
        return f"{payload[1]}.{payload[2]}"
    if c == ord("n") and request_.payload == b"N\x03\x00":
        return struct.unpack(">6h", payload[1:13])
    if c == ord("n"):
        return tuple(payload[1:7])
    if c == ord("d"):
        pos, vel, pwm = struct.unpack(">hhb", payload[3:8])
        return p.MotorState(1, payload[1] != 0, payload[2], pos, vel, pwm)
    if c == ord("c"):
        return p.Ack(payload[1] != 0, payload[2:])
    if c == ord("e"):
        return p.Sensors(payload[1] != 0, tuple(payload[2:18]))
    if c == ord("s"):
        return p.Parameters(payload[1:])
    if c == 193:
        return (payload[1], struct.unpack(">b", payload[2:3])[0], payload[3])
    return None


FUZZED = [
    p.get_firmware(),
    p.set_motor(1, 24, 0),
    p.motor_state(1),
    p.positions(),
    p.flags(),
    p.sensors(),
    p.parameters(1, 240),
    p.error_text(),
]


@given(st.sampled_from(FUZZED), st.binary(min_size=90, max_size=90))
def test_random_payloads_with_a_valid_crc_reach_the_decoder(request_: p.Request, body) -> None:
    payload = bytes((request_.echo,)) + body[: request_.reply_len - 1]
    decoded = request_.decode(p.check_reply(p.reply_frame(payload), request_))
    want = expected(request_, payload)
    if isinstance(decoded, p.FirmwareVersion):
        assert str(decoded) == want
    elif isinstance(decoded, p.ErrorText):
        assert (decoded.command, decoded.code, decoded.axis) == want
        assert len(decoded.text) <= 51 and decoded.text == decoded.text.strip()
    else:
        assert decoded == want


@given(st.sampled_from(FUZZED), st.integers(1, 89), st.binary(min_size=89, max_size=89))
def test_wrong_length_replies_with_a_valid_crc_are_short_or_rejected(
    request_: p.Request, length: int, body: bytes
) -> None:
    payload = bytes((request_.echo,)) + body[: length - 1]
    raw = p.reply_frame(payload)
    if length < request_.reply_len:
        with pytest.raises(ShortReply, match=f"{len(raw)} of {request_.reply_len + 2} bytes"):
            p.check_reply(raw, request_)
    elif length == request_.reply_len:
        assert p.check_reply(raw, request_) == payload
    else:  # the CRC is read at the fixed position: it checks the first reply_len bytes
        try:
            got = p.check_reply(raw, request_)
        except BadCrc:
            return
        assert got == payload[: request_.reply_len]


@given(st.sampled_from(FUZZED), st.binary(min_size=1, max_size=90), st.integers(0, 15))
def test_one_flipped_bit_is_always_caught(request_: p.Request, body: bytes, bit: int) -> None:
    payload = (bytes((request_.echo,)) + body)[: request_.reply_len].ljust(
        request_.reply_len, b"\0"
    )
    raw = bytearray(p.reply_frame(payload))
    raw[(bit // 8) % len(raw)] ^= 1 << (bit % 8)
    with pytest.raises((BadCrc, BadEcho)):
        p.check_reply(bytes(raw), request_)


class ErrorFrameDevice:
    """A device on a real pty that answers every request with an error frame of
    `length` bytes (192, then filler) and, when `text` is set, the error-text request
    with a valid 57-byte text frame built here by hand."""

    def __init__(self, length: int, text: bool) -> None:
        self.master, slave = pty.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave = slave
        self.length, self.text = length, text
        self.requests: list[bytes] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                buf += os.read(self.master, 256)
            except OSError:
                return
            while len(buf) >= 3 and len(buf) >= 5 + buf[2]:
                payload, buf = buf[3 : 3 + buf[2]], buf[5 + buf[2] :]
                self.requests.append(payload)
                os.write(self.master, self._answer(payload))

    def _answer(self, payload: bytes) -> bytes:
        if payload == b"\x00\x00\x00\xc1" and self.text:
            body = bytes((193, ord("C"), 0xF6, 1)) + b"refused by test".ljust(51, b"\0")
            return body + crc_by_hand(body).to_bytes(2, "big")
        return bytes((192, payload[0], 0xFF, 0x12, 0x34))[: self.length]

    def close(self) -> None:
        self._stop.set()
        os.close(self.master)
        os.close(self._slave)


@pytest.mark.parametrize("length", [3, 5])
@pytest.mark.parametrize("text", [True, False])
def test_error_frames_of_either_length_are_one_named_error(length: int, text: bool) -> None:
    dev = ErrorFrameDevice(length, text)
    try:
        arm = Katana.open(dev.path, timeout=0.2, poll_interval=0.01)
        t0 = time.monotonic()
        with pytest.raises(FirmwareError) as info:
            arm.ping()
        if text:
            assert info.value.code == -10 and info.value.text == "refused by test"
            assert info.value.axis == 1
        else:  # the error-text request itself got an error frame: no recursion
            assert info.value.code == 0 and "error text unavailable" in info.value.text
        assert dev.requests == [b"Z", b"\x00\x00\x00\xc1"]  # once each, not retried
        with pytest.raises(FirmwareError, match="on command 0x4e"):
            arm.read_encoders()
        assert len(dev.requests) == 4
        assert time.monotonic() - t0 < 30  # a deadline, not a speed target
        arm.close()
    finally:
        dev.close()
