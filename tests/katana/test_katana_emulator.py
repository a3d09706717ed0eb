"""The emulator's firmware behaviour on a manual clock (no real time involved): speed
limit, status flags, refusal before calibration, calibration, G/H segment buffers,
crash and unblock, faults, and the frame parser's handling of garbage."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.katana import protocol as p
from hardware.katana.crc import crc16_arc
from hardware.katana.model import default_model
from sim_stubs.katana import Faults, FrameParser, KatanaEmulator

MODEL = default_model()
LIMIT = MODEL.velocity_limit  # ticks per 10 ms


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def make(**kw) -> tuple[KatanaEmulator, Clock]:
    clock = Clock()
    return KatanaEmulator(clock=clock, **{"calibrated": True, **kw}), clock


def ask(emu: KatanaEmulator, request: p.Request):
    raw = emu.respond(request.payload)
    assert raw is not None
    return request.decode(p.check_reply(raw, request))


def test_move_at_the_speed_limit_and_flags() -> None:
    emu, clock = make()
    start = ask(emu, p.positions())[0]
    assert ask(emu, p.set_motor(1, p.MOTOR_ON, start - 9000)).ok
    clock.t = 0.1  # 10 firmware ticks
    state = ask(emu, p.motor_state(1))
    assert state.position == start - 10 * LIMIT and state.velocity == -LIMIT
    assert state.msf == p.MSF_MOVING
    clock.t = 0.49
    assert ask(emu, p.motor_state(1)).msf == p.MSF_MOVING
    clock.t = 0.51
    assert ask(emu, p.motor_state(1)) == p.MotorState(1, True, p.MSF_IDLE, start - 9000, 0, 0)
    assert emu.snapshot().joints[0] == pytest.approx(
        MODEL.joints_from_encoders(ask(emu, p.positions()))[0]
    )


def test_time_scale_speeds_up_the_clock() -> None:
    emu, clock = make(time_scale=10.0)
    start = ask(emu, p.positions())[1]
    ask(emu, p.set_motor(2, p.MOTOR_ON, start + 9000))
    clock.t = 0.01
    assert ask(emu, p.positions())[1] == start + 10 * LIMIT


def test_refusal_before_calibration_both_styles() -> None:
    emu, _ = make(calibrated=False)
    here = ask(emu, p.positions())[0]
    assert not ask(emu, p.set_motor(1, p.MOTOR_ON, 0)).ok
    assert ask(emu, p.set_motor(1, p.MOTOR_FREEZE, here)).ok  # motors on where they are
    emu, _ = make(calibrated=False, faults=Faults(refuse_style="error"))
    raw = emu.respond(p.set_motor(1, p.MOTOR_ON, 0).payload)
    assert raw == bytes.fromhex("c0 50 00")  # 192 and its CRC: the 3-byte error frame
    text = ask(emu, p.error_text())
    assert (text.command, text.code, text.axis) == (ord("C"), -1, 1)
    assert "not calibrated" in text.text


def test_calibration_400() -> None:
    emu, clock = make(calibrated=False, calibration_time=8.0)
    assert ask(emu, p.set_motor(0, p.MOTOR_CALIBRATE, 32000)).ok
    clock.t = 4.0
    assert ask(emu, p.flags()) == (p.MSF_CALIBRATING,) * 6
    assert not ask(emu, p.set_motor(1, p.MOTOR_ON, 0)).ok
    clock.t = 8.01
    assert ask(emu, p.flags()) == (p.MSF_IDLE,) * 6
    assert ask(emu, p.positions()) == tuple(m.calibration_park for m in MODEL.motors)
    assert all(emu.snapshot().calibrated)


def test_calibration_search_stops_at_the_mechanical_stop() -> None:
    emu, clock = make(calibrated=False)
    assert ask(emu, p.set_motor(3, p.MOTOR_CALIBRATE, -32000)).ok
    assert ask(emu, p.motor_state(3)).msf == p.MSF_CALIBRATING
    clock.t = 30.0
    state = ask(emu, p.motor_state(3))
    assert (state.msf, state.position, state.velocity) == (p.MSF_MECH_STOP, -31000, 0)
    assert ask(emu, p.set_motor(3, p.MOTOR_FREEZE, -31000, actual=True)).ok
    assert emu.snapshot().calibrated[2]
    assert ask(emu, p.set_motor(3, p.MOTOR_ON, -30000)).ok


def _hold(pos: int, n: int = 50) -> p.Segment:
    return p.Segment(pos, n, pos, 0, 0, 0)


def test_h_segments_buffer_then_run_then_88() -> None:
    emu, clock = make()
    enc = ask(emu, p.positions())
    ramp = p.Segment(enc[0] - 5000, 100, enc[0], 0, -512, 0)  # 100 ticks per 10 ms at the end
    segs = [ramp, *(_hold(e, 100) for e in enc[1:])]
    assert ask(emu, p.trajectory_segment(segs, p.MORE_HOLD, p.EXACT_HOLD)).ok
    clock.t = 0.5
    assert ask(emu, p.flags())[0] == p.MSF_IDLE  # buffered, not started
    assert ask(emu, p.trajectory_segment(segs, p.MORE_LAST, p.EXACT_HOLD)).ok
    clock.t = 1.0  # 50 ticks into the first segment
    assert ask(emu, p.positions())[0] == round(ramp.position(50))
    assert ask(emu, p.flags())[0] == p.MSF_MOVING
    clock.t = 2.6
    assert ask(emu, p.flags())[:5] == (p.MSF_POLY_DONE,) * 5
    assert ask(emu, p.positions())[0] == ramp.target


def test_h_buffer_full_and_speed_limit_refused() -> None:
    emu, _ = make()
    enc = ask(emu, p.positions())
    segs = [_hold(e) for e in enc]
    for _ in range(MODEL.max_segments):
        assert ask(emu, p.trajectory_segment(segs, p.MORE_HOLD)).ok
    assert not ask(emu, p.trajectory_segment(segs, p.MORE_HOLD)).ok
    fast = p.Segment(enc[0] - 5000, 10, enc[0], -64 * 500, 0, 0)
    assert not ask(emu, p.poly_segment(1, fast)).ok


def test_g_segments_start_with_g_plus_128() -> None:
    emu, clock = make()
    enc = ask(emu, p.positions())
    seg = p.Segment(enc[3] + 1000, 100, enc[3], 640, 0, 0)  # 10 ticks per 10 ms
    assert ask(emu, p.poly_segment(4, seg)).ok
    assert ask(emu, p.flags())[3] == p.MSF_IDLE
    assert ask(emu, p.start_segments()).ok
    clock.t = 0.5
    assert ask(emu, p.positions())[3] == enc[3] + 500
    clock.t = 1.01
    assert ask(emu, p.positions())[3] == enc[3] + 1000


def test_crash_then_unblock() -> None:
    emu, clock = make(faults=Faults(crash_motor=2, crash_after_move=0.2))
    enc = ask(emu, p.positions())
    ask(emu, p.set_motor(1, p.MOTOR_ON, enc[0] - 9000))
    ask(emu, p.set_motor(2, p.MOTOR_ON, enc[1] + 9000))
    clock.t = 0.3
    flags = ask(emu, p.flags())
    assert flags[1] == p.MSF_CRASHED and flags[0] == p.MSF_IDLE
    now = ask(emu, p.positions())
    assert now[1] == enc[1] + 20 * LIMIT and now[0] == enc[0] - 20 * LIMIT  # all stopped
    assert not ask(emu, p.set_motor(2, p.MOTOR_ON, enc[1])).ok
    assert ask(emu, p.set_motor(2, p.MOTOR_FREEZE, now[1])).ok
    assert ask(emu, p.flags())[1] == p.MSF_IDLE
    assert ask(emu, p.set_motor(2, p.MOTOR_ON, enc[1])).ok  # the fault fired once


def test_faults_silence_corrupt_drop() -> None:
    emu, _ = make(faults=Faults(silence_after=2))
    assert emu.respond(b"Z") and emu.respond(b"Z")
    assert emu.respond(b"Z") is None
    emu, _ = make(faults=Faults(corrupt_rate=1.0))
    raw = emu.respond(b"Z")
    assert raw is not None and int.from_bytes(raw[-2:], "big") != crc16_arc(raw[:-2])
    emu, _ = make(faults=Faults(drop_rate=1.0))
    assert emu.respond(b"Z") is None and emu.requests == 1


def test_unknown_and_malformed_commands_get_the_error_frame() -> None:
    emu, _ = make()
    assert emu.respond(b"Q") == bytes.fromhex("c0 50 00")
    assert emu.respond(b"C\x01") == bytes.fromhex("c0 50 00")  # too short
    assert emu.respond(b"N\x07\x00")[0] == 192
    assert ask(emu, p.error_text()).code == -13


def test_frame_parser_skips_garbage_and_bad_frames() -> None:
    parser = FrameParser()
    good = p.frame(b"Z")
    bad = good[:-1] + bytes((good[-1] ^ 1,))
    assert parser.feed(b"\xff\x00garbage" + bad + good[:3], 0.0) == []
    assert parser.feed(good[3:], 0.01) == [b"Z"]
    assert parser.bad >= 2
    assert parser.feed(good[:4], 1.0) == []  # half a frame, then nothing …
    assert parser.feed(b"", 1.2) == []  # … is dropped after the inter-byte timeout
    assert parser.feed(good, 1.3) == [b"Z"]


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=80))
def test_any_payload_gets_a_reply_or_silence_never_an_exception(payload: bytes) -> None:
    emu, clock = make()
    for cmd in (payload, bytes((payload[0] & 0x7F | 0x40,)) + payload[1:]):
        reply = emu.respond(cmd)
        assert reply is None or int.from_bytes(reply[-2:], "big") == crc16_arc(reply[:-2])
        clock.t += 0.37
    assert ask(emu, p.ping()) == p.Echo()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=40), max_size=8))
def test_parser_survives_any_byte_stream(chunks: list[bytes]) -> None:
    parser = FrameParser()
    for i, chunk in enumerate(chunks):
        for payload in parser.feed(chunk, i * 0.01):
            assert 0 < len(payload) < 256
    parser.feed(b"", 10.0)  # anything half-received is dropped
    assert parser.feed(p.frame(b"Z"), 10.01) == [b"Z"]
