"""The emulator's wire format pinned by worked examples written out by hand (docs/katana.md,
"Emulator"): the CRC check value, the request frames of the protocol description, the
replies byte for byte, the 3-byte error frame, the error text, the raw error-text request
KNI sends, the `S` layout, and the frame parser's handling of garbage. None of it goes
through the driver's codec, so a mistake mirrored in the driver shows up here."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_stubs.katana import FrameParser, KatanaFirmware, crc16_arc, request_frame
from sim_stubs.katana.probe import ManualClock, set_motor


def textbook_crc(data: bytes) -> int:
    """CRC-16/ARC the long way: reflect each byte, shift MSB first through the polynomial
    0x8005, reflect the 16-bit result."""

    def reflect(v: int, bits: int) -> int:
        return int(f"{v:0{bits}b}"[::-1], 2)

    crc = 0
    for byte in data:
        crc ^= reflect(byte, 8) << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return reflect(crc, 16)


def fw(calibrated: bool = True) -> KatanaFirmware:
    return KatanaFirmware(calibrated=calibrated, clock=ManualClock())


def test_crc_check_value_and_an_independent_computation() -> None:
    assert crc16_arc(b"123456789") == 0xBB3D == textbook_crc(b"123456789")
    for data in (b"B", b"\xc0", b"z", bytes(range(256))):
        assert crc16_arc(data) == textbook_crc(data)


@pytest.mark.parametrize(
    ("payload", "wire"),
    [
        (b"B", "01 18 01 42 31 80"),  # get firmware
        (b"D\x01", "01 18 02 44 01 C0 F2"),  # read motor 1
        (b"N\x03\x00", "01 18 03 4E 03 00 E7 60"),  # read all positions
    ],
)
def test_request_frames_of_the_protocol_description(payload: bytes, wire: str) -> None:
    raw = bytes.fromhex(wire)
    assert request_frame(payload) == raw
    assert FrameParser().feed(raw, 0.0) == [payload]


# replies of a calibrated arm at its park position (30000, −30000, −30000, 30000 ×3)
@pytest.mark.parametrize(
    ("query", "reply"),
    [
        ("42", "62 03 08 e8 a0"),  # b, version 3, revision 8
        ("5a", "7a e3 81"),  # z
        ("44 01", "64 01 08 75 30 00 00 00 98 94"),  # d, ok, msf 8, 30000, vel 0, pwm 0
        ("4e 03 00", "6e 75 30 8a d0 8a d0 75 30 75 30 75 30 64 b1"),  # 30000 = 7530, −30000 = 8ad0
        ("4e 01 00", "6e 08 08 08 08 08 08 00 00 00 00 00 00 dd 32"),  # one msf byte per motor
        ("53 01 03 32 32 00", "73 01 03 32 32 00 28 82"),  # S: the values in bytes 3–5
        ("53 01 f3 00 00 00", "73 01 f3 b4 b4 00 a1 32"),  # read back block 3: 180, 180
        ("56 01 20", "76 01 01 02 01 00 00 00 00 00 00 00 00 93 e3"),  # byte 6: PWM controller
        ("41 00 01", "61 01 50 e8"),
        ("45 0f", "65 01" + " 00" * 16 + " 43 5f"),
        ("54 72 00 00 00", "c0 50 00"),  # T (digital I/O): not implemented → error frame
        ("58", "c0 50 00"),  # X (command table): likewise
    ],
)
def test_replies_byte_for_byte(query: str, reply: str) -> None:
    raw = fw().respond(bytes.fromhex(query))
    assert raw == bytes.fromhex(reply)
    assert int.from_bytes(raw[-2:], "big") == textbook_crc(raw[:-2])


def test_speed_limits_are_read_back_from_bytes_3_to_5() -> None:
    f = fw()
    assert f.respond(bytes.fromhex("53 01 03 32 32 00"))[:6] == bytes.fromhex("73 01 03 32 32 00")
    assert f.respond(bytes.fromhex("53 01 f3 00 00 00"))[:6] == bytes.fromhex("73 01 f3 32 32 00")


def test_set_motor_request_and_reply() -> None:
    f = fw()
    assert set_motor(1, 24, 20000) == bytes.fromhex("43 01 18 4e 20")
    assert f.respond(bytes.fromhex("43 01 18 4e 20"))[:3] == bytes.fromhex("63 01 01")
    # SID + 128 sets the actual position; the reply echoes that byte
    assert f.respond(bytes.fromhex("43 86 08 75 30"))[:3] == bytes.fromhex("63 01 86")


def test_refusal_ok0_then_error_text() -> None:
    f = fw(calibrated=False)
    assert f.respond(bytes.fromhex("43 01 18 4e 20")) == bytes.fromhex("63 00 00 1e f0")
    text = f.respond(bytes.fromhex("00 00 00 c1"))
    assert len(text) == 57 and text[:4] == bytes.fromhex("c1 43 ff 01")  # cmd C, −1, axis 1
    assert text[4:55].rstrip(b"\0") == b"motor 1 not calibrated"
    assert int.from_bytes(text[-2:], "big") == textbook_crc(text[:-2])


def test_refusal_as_the_3_byte_error_frame() -> None:
    from sim_stubs.katana import Faults

    f = KatanaFirmware(clock=ManualClock(), faults=Faults(refuse_style="error"))
    assert f.respond(bytes.fromhex("43 01 18 4e 20")) == bytes.fromhex("c0 50 00")
    assert f.respond(bytes.fromhex("00 00 00 c1"))[:4] == bytes.fromhex("c1 43 ff 01")


def test_malformed_requests_get_the_error_frame() -> None:
    f = fw()
    for q in ("51", "43 01", "44", "4e 07 00", "53 01 03 32 32", "48 00"):
        assert f.respond(bytes.fromhex(q)) == bytes.fromhex("c0 50 00"), q
    assert f.respond(bytes.fromhex("00 00 00 c1"))[2:3] == b"\xf3"  # −13: unknown command


def test_parser_takes_the_raw_error_text_request_as_kni_sends_it() -> None:
    parser = FrameParser()
    assert parser.feed(bytes.fromhex("00 00"), 0.0) == []  # the start of it: wait
    assert parser.feed(bytes.fromhex("00 c1") + request_frame(b"Z"), 0.01) == [
        bytes.fromhex("00 00 00 c1"),
        b"Z",
    ]
    assert parser.feed(request_frame(bytes.fromhex("00 00 00 c1")), 0.02) == [
        bytes.fromhex("00 00 00 c1")
    ]


def test_parser_skips_garbage_and_bad_frames() -> None:
    parser = FrameParser()
    good = request_frame(b"Z")
    bad = good[:-1] + bytes((good[-1] ^ 1,))
    assert parser.feed(b"\xff\x00garbage" + bad + good[:3], 0.0) == []
    assert parser.feed(good[3:], 0.01) == [b"Z"]
    assert parser.bad >= 2
    assert parser.feed(good[:4], 1.0) == []  # half a frame, then nothing …
    assert parser.feed(b"", 1.2) == []  # … is dropped after the inter-byte timeout
    assert parser.feed(good, 1.3) == [b"Z"]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=40), max_size=8))
def test_parser_survives_any_byte_stream(chunks: list[bytes]) -> None:
    parser = FrameParser()
    for i, chunk in enumerate(chunks):
        for payload in parser.feed(chunk, i * 0.01):
            assert 0 < len(payload) < 256
    parser.feed(b"", 10.0)  # anything half-received is dropped
    assert parser.feed(request_frame(b"Z"), 10.01) == [b"Z"]


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=80))
def test_any_payload_gets_a_checked_reply_or_silence(payload: bytes) -> None:
    clock = ManualClock()
    f = KatanaFirmware(calibrated=True, clock=clock)
    # as sent, and with its first byte made a known command letter
    for q in (payload, bytes((payload[0] & 0x1F | 0x40,)) + payload[1:]):
        reply = f.respond(q)
        assert reply is None or int.from_bytes(reply[-2:], "big") == textbook_crc(reply[:-2])
        clock.t += 0.37
    assert f.respond(b"Z") == bytes.fromhex("7a e3 81")


def test_the_emulator_imports_nothing_from_hardware() -> None:
    import subprocess
    import sys

    code = (
        "import sys, sim_stubs.katana, sim_stubs.katana.cli, sim_stubs.katana.probe; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'hardware'))"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr
