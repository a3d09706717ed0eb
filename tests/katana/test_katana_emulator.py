"""The emulator's firmware behaviour on a manual clock (no real time involved), spoken to in
raw payloads: moves at the speed limit and at limits set with `S`, status flags, refusal
before calibration, the firmware's own calibrations, G/H segment buffers, crash and
unblock, and the seeded faults."""

from __future__ import annotations

import struct

from sim_stubs.katana import Faults, KatanaFirmware
from sim_stubs.katana.probe import ManualClock, ask, encoders, flags, motor, refused, set_motor

LIMIT = 180  # ticks per 10 ms: the firmware's top speed
PARK = (30000, -30000, -30000, 30000, 30000, 30000)


def make(**kw) -> tuple[KatanaFirmware, ManualClock]:
    clock = ManualClock()
    return KatanaFirmware(clock=clock, **{"calibrated": True, **kw}), clock


def h_row(segments: list[tuple[int, int, int, int, int, int]], more: int, exact: int = 1) -> bytes:
    """`H`: per motor (duration, target, p0, p1, p2, p3), then moreflag, exactflag."""
    return b"H" + b"".join(struct.pack(">6h", *s) for s in segments) + bytes((more, exact))


def hold(pos: int, n: int = 50) -> tuple[int, int, int, int, int, int]:
    return (n, pos, pos, 0, 0, 0)


def test_move_at_the_speed_limit_and_flags() -> None:
    f, clock = make()
    assert ask(f, set_motor(1, 24, 21000)) == b"c\x01\x01"
    clock.t = 0.1  # 10 firmware ticks
    assert motor(f, 1) == (16, 30000 - 10 * LIMIT, -LIMIT)
    clock.t = 0.49
    assert motor(f, 1)[0] == 16
    clock.t = 0.51  # 9000 ticks at 180 per 10 ms: 0.5 s
    assert motor(f, 1) == (8, 21000, 0)


def test_speed_limits_bound_every_following_move() -> None:
    f, clock = make()
    assert ask(f, bytes.fromhex("53 01 03 32 32 00"))[3:6] == bytes((50, 50, 0))
    ask(f, set_motor(1, 24, 20000))  # 10,000 ticks at 50 per 10 ms: 2 s
    clock.t = 1.0
    assert motor(f, 1) == (16, 25000, -50)
    clock.t = 1.99
    assert motor(f, 1)[0] == 16
    clock.t = 2.01
    assert motor(f, 1) == (8, 20000, 0)
    # separate limits up and down (positive, negative)
    ask(f, bytes.fromhex("53 02 03 64 14 00"))  # up 100, down 20
    ask(f, set_motor(2, 24, -29000))
    clock.t += 0.1
    assert motor(f, 2)[1:] == (-29000, 0)  # 1000 up at 100 per 10 ms: 0.1 s
    ask(f, set_motor(2, 24, -30000))
    clock.t += 0.1
    assert motor(f, 2)[1:] == (-29200, -20)


def test_speed_limit_zero_is_refused() -> None:
    f, _ = make()
    assert refused(ask(f, bytes.fromhex("53 01 03 00 32 00")))


def test_time_scale_speeds_up_the_clock() -> None:
    f, clock = make(time_scale=10.0)
    ask(f, set_motor(2, 24, -21000))
    clock.t = 0.01  # 0.1 emulated s
    assert encoders(f)[1] == -30000 + 10 * LIMIT
    assert f.now() == 0.1


def test_refusal_before_calibration_both_styles() -> None:
    f, _ = make(calibrated=False)
    here = encoders(f)[0]
    assert refused(ask(f, set_motor(1, 24, 0)))
    assert ask(f, set_motor(1, 8, here)) == b"c\x01\x01"  # motors on where they are
    f, _ = make(calibrated=False, faults=Faults(refuse_style="error"))
    assert f.respond(set_motor(1, 24, 0)) == bytes.fromhex("c0 50 00")
    text = ask(f, bytes.fromhex("00 00 00 c1"))
    assert text[1:4] == bytes((ord("C"), 0xFF, 1)) and b"not calibrated" in text


def test_all_motor_calibration_c_0_4() -> None:
    f, clock = make(calibrated=False, calibration_time=8.0)
    assert ask(f, set_motor(0, 4, 32000)) == b"c\x01\x00"
    clock.t = 4.0
    assert flags(f) == (4,) * 6
    assert refused(ask(f, set_motor(1, 24, 0)))  # busy calibrating
    clock.t = 8.01
    assert flags(f) == (8,) * 6
    assert encoders(f) == PARK
    assert all(f.snapshot().calibrated)


def test_calibrate_flag_search_stops_at_the_mechanical_stop() -> None:
    f, clock = make(calibrated=False)
    assert ask(f, set_motor(3, 4, -32000))[1] == 1
    assert motor(f, 3)[0] == 4
    clock.t = 30.0
    assert motor(f, 3) == (1, -31000, 0)  # msf 1: at the mechanical stop
    assert ask(f, set_motor(3, 8, -31000, actual=True))[1] == 1
    assert f.snapshot().calibrated[2]
    assert ask(f, set_motor(3, 24, -30000))[1] == 1


def test_h_segments_buffer_then_run_then_88() -> None:
    f, clock = make()
    ramp = (100, 25000, 30000, 0, -512, 0)  # −0.5·u² ticks: −5000 after 100 ticks
    row = [ramp, *(hold(e, 100) for e in PARK[1:])]
    assert ask(f, h_row(row, more=2)) == b"h\x01\x00"
    clock.t = 0.5
    assert flags(f)[0] == 8  # buffered, not started
    assert ask(f, h_row(row, more=1))[1] == 1
    clock.t = 1.0  # 50 ticks into the first segment: 30000 − 512·2500/1024
    assert encoders(f)[0] == 28750
    assert flags(f)[0] == 16
    clock.t = 2.6
    assert flags(f)[:5] == (88,) * 5
    assert encoders(f)[0] == 25000


def test_h_without_the_gripper_leaves_it_alone() -> None:
    f, clock = make()
    row = [hold(e) for e in PARK[:5]] + [(50, 5000, 30000, -64 * 500, 0, 0)]  # too fast
    assert ask(f, h_row(row, more=1, exact=1 + 2))[1] == 1
    clock.t = 1.0
    assert encoders(f)[5] == 30000 and flags(f)[5] == 8


def test_h_buffer_full_and_speed_limit_refused() -> None:
    f, _ = make()
    row = [hold(e) for e in PARK]
    for _ in range(16):
        assert ask(f, h_row(row, more=2))[1] == 1
    assert refused(ask(f, h_row(row, more=2)))
    fast = b"G\x01" + struct.pack(">6h", 25000, 10, 30000, -64 * 500, 0, 0)  # 500 per 10 ms
    assert refused(ask(f, fast))


def test_g_segments_start_with_g_plus_128() -> None:
    f, clock = make()
    seg = b"G\x04" + struct.pack(">6h", 31000, 100, 30000, 640, 0, 0)  # 10 ticks per 10 ms
    assert ask(f, seg) == b"g\x01"
    assert flags(f)[3] == 8
    assert ask(f, b"\xc7\x01\x01") == b"\xe7\x01"
    clock.t = 0.5
    assert encoders(f)[3] == 30500
    clock.t = 1.01
    assert encoders(f)[3] == 31000 and flags(f)[3] == 88


def test_crash_then_unblock() -> None:
    f, clock = make(faults=Faults(crash_motor=2, crash_after_move=0.2))
    ask(f, set_motor(1, 24, 21000))
    ask(f, set_motor(2, 24, -21000))
    clock.t = 0.3
    assert flags(f)[:2] == (8, 40)
    now = encoders(f)
    assert now[:2] == (30000 - 20 * LIMIT, -30000 + 20 * LIMIT)  # every motor stopped
    assert refused(ask(f, set_motor(2, 24, -30000)))
    assert ask(f, set_motor(2, 8, now[1]))[1] == 1  # KNI's unBlock: freeze where it is
    assert flags(f)[1] == 8
    assert ask(f, set_motor(2, 24, -30000))[1] == 1  # the fault fired once
    clock.t = 1.0
    assert flags(f)[1] == 8 and encoders(f)[1] == -30000


def test_crash_fault_waits_for_a_move_that_lasts() -> None:
    f, clock = make(faults=Faults(crash_motor=1, crash_after_move=0.5))
    ask(f, set_motor(1, 24, 29000))  # 0.06 s: over before the crash is due
    clock.t = 1.0
    assert flags(f)[0] == 8
    ask(f, set_motor(1, 24, 10000))  # 19000 ticks: 1.06 s
    clock.t = 1.6
    assert flags(f)[0] == 40 and encoders(f)[0] == 29000 - 50 * LIMIT


def test_faults_silence_corrupt_drop() -> None:
    f, _ = make(faults=Faults(silence_after=2))
    assert f.respond(b"Z") and f.respond(b"Z")
    assert f.respond(b"Z") is None
    f, _ = make(faults=Faults(corrupt_rate=1.0))
    raw = f.respond(b"Z")
    assert raw is not None and raw[:1] == b"z" and raw != bytes.fromhex("7a e3 81")
    f, _ = make(faults=Faults(drop_rate=1.0))
    assert f.respond(b"Z") is None and f.requests == 1


def test_faults_are_seeded() -> None:
    def pattern(seed: int) -> list[str]:
        f, _ = make(faults=Faults(corrupt_rate=0.3, drop_rate=0.1, seed=seed))
        out = []
        for _ in range(200):
            raw = f.respond(b"Z")
            out.append(
                "lost" if raw is None else "ok" if raw == bytes.fromhex("7a e3 81") else "bad"
            )
        return out

    a = pattern(3)
    assert a == pattern(3) and a != pattern(4)
    assert 30 < a.count("bad") < 90 and 5 < a.count("lost") < 40
