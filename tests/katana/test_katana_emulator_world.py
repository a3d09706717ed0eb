"""The emulator's in-process API for the simulated world: encoders and joint angles, a
motor blocked by an object (the gripper closing on it), a crash from outside, the clock
and its scale, and serving the firmware on a real pty and a TCP port from threads."""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest
import serial

from sim_stubs.katana import KATANA_6M180, KatanaFirmware, request_frame
from sim_stubs.katana.probe import (
    ManualClock,
    ask,
    check,
    encoders,
    flags,
    motor,
    refused,
    set_motor,
)

GRIPPER = 5  # 0-based index of the gripper motor


def make(**kw) -> tuple[KatanaFirmware, ManualClock]:
    clock = ManualClock()
    return KatanaFirmware(clock=clock, **{"calibrated": True, **kw}), clock


def test_encoders_and_joint_angles_follow_the_motion() -> None:
    f, clock = make()
    assert f.motor_encoders() == encoders(f)
    ask(f, set_motor(1, 24, 21000))
    clock.t = 0.25
    assert f.motor_encoders()[0] == 30000 - 25 * 180 == encoders(f)[0]
    assert f.joint_angles()[0] == pytest.approx(KATANA_6M180.joints[0].kni_angle(25500))


def test_gripper_closing_on_an_object_stops_there() -> None:
    f, clock = make()
    ask(f, set_motor(6, 24, -16768))  # close: 46768 ticks at 180 per 10 ms, 2.6 s
    clock.t = 0.5
    assert f.motor_encoders()[GRIPPER] == 30000 - 9000
    f.block_motor(GRIPPER, 5000)  # the pads will touch the object at 5000
    clock.t = 1.5
    assert motor(f, 6) == (16, 5000, 0)  # pressing, not moving
    clock.t = 3.0  # past the end of the close
    assert motor(f, 6) == (8, 5000, 0)
    f.block_motor(GRIPPER, 5000)  # standing at it: blocks its last direction (closing)
    ask(f, set_motor(6, 24, 31000))  # opening moves away from the object
    clock.t = 3.5
    assert motor(f, 6)[1] == 5000 + 9000
    f.block_motor(GRIPPER, None)
    ask(f, set_motor(6, 24, -16768))
    clock.t = 10.0
    assert motor(f, 6) == (8, -16768, 0)


def test_a_motor_found_past_the_block_is_held_back_to_it() -> None:
    f, clock = make()
    ask(f, set_motor(6, 24, 0))
    clock.t = 1.0  # at 12000, closing
    f.block_motor(GRIPPER, 12500)  # the world saw the contact a little late
    assert f.motor_encoders()[GRIPPER] == 12500
    clock.t = 2.0
    assert motor(f, 6) == (8, 12500, 0)


def test_removing_a_block_lets_the_move_go_on() -> None:
    f, clock = make()
    f.block_motor(GRIPPER, 10000)  # standing still: blocks towards 10000
    ask(f, set_motor(6, 24, 0))
    clock.t = 1.5
    assert f.motor_encoders()[GRIPPER] == 10000
    f.block_motor(GRIPPER, None)
    clock.t = 1.7
    assert f.motor_encoders()[GRIPPER] == 10000 - 20 * 180


def test_a_block_with_crash_limits_on_crashes_the_motor() -> None:
    f, clock = make()
    ask(f, b"A\x06\x01")
    ask(f, bytes.fromhex("53 06 05 01 f4 00"))  # crash limit 500 ticks
    f.block_motor(GRIPPER, 20000)
    ask(f, set_motor(6, 24, 0))
    clock.t = 10000 / 18000 + 0.01  # at the object
    assert motor(f, 6)[:2] == (16, 20000)
    clock.t += 500 / 18000  # the set point 500 ticks past it
    assert motor(f, 6) == (40, 20000, 0)


def test_crash_motor_from_outside() -> None:
    f, clock = make()
    ask(f, set_motor(1, 24, 21000))
    ask(f, set_motor(3, 24, -21000))
    clock.t = 0.1
    f.crash_motor(2)
    clock.t = 1.0
    assert flags(f) == (8, 8, 40, 8, 8, 8)
    assert encoders(f)[0] == 30000 - 1800 and encoders(f)[2] == -30000 + 1800  # all stopped
    assert refused(ask(f, set_motor(3, 24, -30000)))
    ask(f, set_motor(3, 8, encoders(f)[2]))  # freeze: unblocked
    assert flags(f)[2] == 8
    with pytest.raises(IndexError):
        f.crash_motor(6)
    with pytest.raises(IndexError):
        f.block_motor(-1, 0)
    with pytest.raises(ValueError, match="not finite"):
        f.block_motor(GRIPPER, float("nan"))  # type: ignore[arg-type]


def test_clock_and_its_scale() -> None:
    f, clock = make(time_scale=2.0)
    clock.t = 1.0
    assert f.now() == 2.0
    f.time_scale = 10.0  # from here on ten times real time, without a jump
    assert f.now() == 2.0
    clock.t = 1.5
    assert f.now() == 7.0 and f.time_scale == 10.0
    with pytest.raises(ValueError):
        f.time_scale = 0.0


def read_reply(port: serial.Serial, size: int) -> bytes:
    """`size` bytes from `port` within 2 s (its own deadline)."""
    deadline, out = time.monotonic() + 2.0, b""
    while len(out) < size and time.monotonic() < deadline:
        out += port.read(size - len(out))
    return out


def test_serve_on_a_pty_and_on_tcp_then_close() -> None:
    f = KatanaFirmware(calibrated=True, time_scale=25.0)
    path = f.serve_pty()
    port = f.serve_tcp(0)
    try:
        with serial.Serial(path, 57600, timeout=0.1) as tty:
            tty.write(request_frame(b"N\x03\x00"))
            assert check(read_reply(tty, 15))[1:3] == (30000).to_bytes(2, "big")
        with socket.create_connection(("127.0.0.1", port), timeout=2.0) as sock:
            sock.sendall(request_frame(b"B"))
            assert check(sock.recv(5)) == b"b\x03\x08"
    finally:
        f.close()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1.0)


def test_the_world_reads_while_a_driver_talks() -> None:
    f = KatanaFirmware(calibrated=True, time_scale=25.0)
    errors: list[BaseException] = []
    done = threading.Event()

    def world() -> None:
        try:
            while not done.is_set():
                f.motor_encoders(), f.joint_angles(), f.snapshot()
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    th = threading.Thread(target=world)
    th.start()
    try:
        for i in range(300):
            ask(f, set_motor(1 + i % 5, 24, encoders(f)[i % 5] + (-100 if i % 2 else 100)))
    finally:
        done.set()
        th.join(5.0)
    assert not errors and not th.is_alive()


def test_a_crash_is_never_dated_before_its_cause() -> None:
    f, clock = make()
    f.block_motor(0, 25000)
    ask(f, set_motor(1, 24, 20000))
    ask(f, set_motor(2, 24, -20000))  # 10000 ticks: 0.56 s
    clock.t = 0.5  # motor 1 pressed at 25000 since 0.28 s, its set point 4000 past it
    ask(f, b"A\x01\x01")  # crash limits on now: it crashes now, not back at 0.32 s
    assert flags(f)[:2] == (40, 8)
    assert encoders(f)[:2] == (25000, -30000 + 50 * 180)  # motor 2 stopped at 0.5 s


def test_a_polynomial_against_a_block_stalls_then_crashes() -> None:
    f, clock = make()
    ask(f, b"A\x04\x01")
    f.block_motor(3, 29000)
    seg = b"G\x04" + struct.pack(">6h", 25000, 100, 30000, -64 * 50, 0, 0)  # −50 per 10 ms
    assert ask(f, seg)[1] == 1 and ask(f, b"\xc7\x01\x01")[1] == 1
    clock.t = 0.1  # at the block after 0.2 s
    assert motor(f, 4) == (16, 29500, -50)
    clock.t = 0.3
    assert motor(f, 4) == (16, 29000, 0)
    clock.t = 0.4  # 800 ticks past the block at 0.36 s
    assert motor(f, 4) == (40, 29000, 0)


def test_tcp_clients_come_and_go_and_the_port_can_be_served_again() -> None:
    f = KatanaFirmware(calibrated=True)
    port = f.serve_tcp(0)
    try:
        for _ in range(3):  # one client after the other
            with socket.create_connection(("127.0.0.1", port), timeout=2.0) as sock:
                sock.sendall(request_frame(b"Z"))
                assert check(sock.recv(3)) == b"z"
    finally:
        f.close()
    g = KatanaFirmware(calibrated=True)  # a new emulator on the same port at once
    try:
        assert g.serve_tcp(port) == port
        with socket.create_connection(("127.0.0.1", port), timeout=2.0) as sock:
            sock.sendall(request_frame(b"B"))
            assert check(sock.recv(5)) == b"b\x03\x08"
    finally:
        g.close()


def test_a_block_removed_after_the_move_ended_lets_the_gripper_close_on() -> None:
    f, clock = make()
    ask(f, set_motor(6, 24, -16768))
    f.block_motor(GRIPPER, 5000)  # closed on an object
    clock.t = 4.0  # the nominal close has ended: idle at the object
    assert motor(f, 6) == (8, 5000, 0)
    f.block_motor(GRIPPER, None)  # the object slipped out: the set point is still closed
    clock.t = 4.5
    assert f.motor_encoders()[GRIPPER] == 5000 - 50 * 180
    clock.t = 10.0
    assert motor(f, 6) == (8, -16768, 0)


def test_a_new_command_forgets_the_held_target() -> None:
    f, clock = make()
    ask(f, set_motor(6, 24, -16768))
    f.block_motor(GRIPPER, 5000)
    clock.t = 4.0
    ask(f, set_motor(6, 8, 5000))  # freeze where it stands
    f.block_motor(GRIPPER, None)
    clock.t = 5.0
    assert f.motor_encoders()[GRIPPER] == 5000
