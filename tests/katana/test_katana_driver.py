"""The real driver against the emulator over a real pty: calibration (both styles),
reading, moves, trajectories (H and G), gripper, crash and recovery, stop, and the named
errors for silence, corrupted replies, refusals and out-of-range targets."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from hardware.katana import protocol as p
from hardware.katana.errors import (
    BadCrc,
    DeviceTimeout,
    FirmwareError,
    MotorCrashed,
    MoveAborted,
    MoveTimeout,
    NotCalibrated,
    TargetOutOfRange,
)
from hardware.katana.model import default_model
from sim_stubs.katana import Faults

pytestmark = pytest.mark.timeout(30)
MODEL = default_model()
Q = np.array([0.5, 1.0, 0.3, -0.2, 0.4])


def assert_reached(joints: np.ndarray, target) -> None:
    """Within the model's move tolerance, counted in encoder ticks per joint."""
    ticks = np.abs(np.asarray(joints) - np.asarray(target)) * MODEL.ticks_per_rad
    assert ticks.max() <= MODEL.move_tolerance, ticks


def settle(arm):
    """The state once no motor moves (a freeze at the position read a moment earlier
    makes the arm go back those few ticks)."""
    while arm.read_state().moving:
        pass
    return arm.read_state()  # the encoders read before the flags in that last state


def test_info_and_read_match_the_emulator(emulated_arm) -> None:
    arm, emu = emulated_arm()
    info = arm.info()
    assert info.firmware == "3.8" and "6M180" in info.identification
    state = arm.read_state()
    snap = emu.snapshot()
    assert state.encoders == tuple(round(e) for e in snap.encoders)
    np.testing.assert_allclose(state.joints, snap.joints, atol=1e-9)
    assert state.flags == (8,) * 6 and not state.moving


def test_motion_before_calibration_is_refused_then_calibrate_400(emulated_arm) -> None:
    arm, emu = emulated_arm(calibrated=False)
    before = emu.snapshot().encoders
    with pytest.raises(NotCalibrated):
        arm.move_joints(Q)
    assert emu.snapshot().encoders == before
    arm.calibrate()
    snap = emu.snapshot()
    assert all(snap.calibrated) and snap.flags == (8,) * 6
    arm.move_joints(Q)
    assert_reached(arm.read_joints(), Q)


def test_refusal_with_the_firmware_error_frame(emulated_arm) -> None:
    arm, _ = emulated_arm(calibrated=False, faults=Faults(refuse_style="error"))
    with pytest.raises(NotCalibrated, match="firmware error -1: motor 1 not calibrated"):
        arm.move_joints(Q)
    with pytest.raises(FirmwareError) as info:
        arm.transport.exchange(p.Request(b"Q", 2, lambda b: b))
    assert info.value.code == -13 and "unknown command" in info.value.text


def test_calibrate_300_style_motor_by_motor(emulated_arm) -> None:
    model = dataclasses.replace(MODEL, calibration="300")
    arm, emu = emulated_arm(calibrated=False, model=model)
    arm.calibrate()
    snap = emu.snapshot()
    assert all(snap.calibrated)
    park = [m.calibration_park for m in MODEL.motors]
    assert np.abs(np.array(snap.encoders) - park).max() <= MODEL.move_tolerance
    arm.move_joints(Q)


def test_move_and_read(emulated_arm) -> None:
    arm, emu = emulated_arm()
    targets = arm.move_joints(Q)
    assert targets == dict(zip(range(1, 6), MODEL.encoders_from_joints(Q), strict=True))
    enc = np.array(emu.snapshot().encoders[:5])
    assert np.abs(enc - list(targets.values())).max() <= MODEL.move_tolerance
    assert_reached(arm.read_joints(), Q)


@pytest.mark.parametrize("style", ["H", "G"])
def test_trajectory(emulated_arm, style: str) -> None:
    arm, emu = emulated_arm(model=dataclasses.replace(MODEL, trajectory=style))
    arm.move_joints([0.0, 1.0, 0.0, 0.0, 0.0])
    points = np.array(
        [[0.2, 1.1, 0.2, -0.1, 0.1], [0.4, 1.2, 0.3, -0.2, 0.2], [0.3, 0.9, 0.1, 0.1, -0.1]]
    )
    plan = arm.follow_trajectory([0.8, 1.6, 2.6], points)
    assert len(plan.segments) == 3 and plan.total_time == pytest.approx(2.6)
    assert_reached(arm.read_joints(), points[-1])
    if style == "H":
        assert emu.snapshot().flags[:5] == (p.MSF_POLY_DONE,) * 5


def test_trajectory_checks_speed_before_sending(emulated_arm) -> None:
    arm, emu = emulated_arm()
    sent = emu.requests
    with pytest.raises(TargetOutOfRange, match="speed limit|16-bit"):
        arm.follow_trajectory([0.05], [[2.5, 1.0, 0.0, 0.0, 0.0]])
    assert emu.requests == sent + 1  # only the encoder read that gives the start


def test_gripper(emulated_arm) -> None:
    arm, emu = emulated_arm()
    arm.gripper(close=True)
    assert arm.read_state().gripper == pytest.approx(0.0, abs=0.01)
    arm.gripper(close=False)
    assert emu.snapshot().encoders[5] == pytest.approx(MODEL.gripper.open_encoder, abs=100)


def test_crash_and_recovery(emulated_arm) -> None:
    arm, emu = emulated_arm(faults=Faults(crash_motor=2, crash_after_move=0.3))
    with pytest.raises(MotorCrashed) as info:
        arm.move_joints([0.0, 0.5, 0.0, 0.0, 0.0])
    assert info.value.motors == (2,)
    assert emu.snapshot().flags[1] == p.MSF_CRASHED
    with pytest.raises(MotorCrashed):  # a crashed arm refuses motion
        arm.move_joints(Q)
    assert arm.recover() == (2,)
    assert p.MSF_CRASHED not in arm.read_flags()
    arm.move_joints([0.0, 0.5, 0.0, 0.0, 0.0])


def test_silent_arm_gives_a_timeout(emulated_arm) -> None:
    arm, emu = emulated_arm(faults=Faults(silence_after=2), timeout=0.1)
    arm.ping()
    arm.read_encoders()
    with pytest.raises(DeviceTimeout, match="no reply.*after 3 tries"):
        arm.read_encoders()
    assert emu.requests == 5 and arm.transport.stats.retries == 2


def test_corrupt_crc_is_retried_then_named(emulated_arm) -> None:
    arm, emu = emulated_arm(faults=Faults(corrupt_rate=1.0))
    with pytest.raises(BadCrc, match="after 3 tries"):
        arm.read_encoders()
    assert emu.requests == 3 and arm.transport.stats.retries == 2


def test_dropped_and_corrupted_replies_are_survived_by_retries(emulated_arm) -> None:
    arm, emu = emulated_arm(faults=Faults(corrupt_rate=0.2, drop_rate=0.1, seed=3), timeout=0.05)
    for _ in range(30):
        assert len(arm.read_encoders()) == 6
    assert arm.transport.stats.retries > 0 and arm.transport.stats.failures == 0


def test_out_of_range_target_is_refused_before_sending(emulated_arm) -> None:
    arm, emu = emulated_arm()
    sent = emu.requests
    for bad in ([3.2, 1.0, 0, 0, 0], [0, -0.2, 0, 0, 0], [0, 1, 0, 0, np.nan], [0, 1, 0, 0]):
        with pytest.raises(TargetOutOfRange):
            arm.move_joints(bad)
    with pytest.raises(TargetOutOfRange, match="motor 6 encoder target 31001"):
        arm.move_encoders({6: 31001})
    assert emu.requests == sent


def test_stop_from_another_thread_aborts_the_move(emulated_arm) -> None:
    arm, emu = emulated_arm(time_scale=2.0)
    errors: list[BaseException] = []

    def move() -> None:
        try:
            arm.move_joints([2.5, 1.0, 0.0, 0.0, 0.0])
        except BaseException as e:  # noqa: BLE001 - collected for the assertion
            errors.append(e)

    th = threading.Thread(target=move)
    th.start()
    while not arm.read_state().moving:
        pass
    arm.stop()
    th.join(5)
    assert len(errors) == 1 and isinstance(errors[0], MoveAborted)
    settled = settle(arm)
    assert abs(settled.encoders[0] - MODEL.encoders_from_joints([2.5, 1.0, 0, 0, 0])[0]) > 1000
    assert tuple(map(round, emu.snapshot().encoders)) == settled.encoders  # it stays put


def test_move_timeout_stops_the_arm(emulated_arm) -> None:
    arm, emu = emulated_arm(time_scale=1.0)
    with pytest.raises(MoveTimeout):
        arm.move_joints([2.5, 1.0, 0.0, 0.0, 0.0], timeout=0.1)
    settled = settle(arm)
    assert abs(settled.encoders[0] - MODEL.encoders_from_joints([2.5, 1.0, 0, 0, 0])[0]) > 1000


def test_concurrent_callers_never_interleave_frames(emulated_arm) -> None:
    arm, emu = emulated_arm()
    failures: list[BaseException] = []

    def reader() -> None:
        try:
            for _ in range(100):
                arm.read_state()
        except BaseException as e:  # noqa: BLE001
            failures.append(e)

    threads = [threading.Thread(target=reader) for _ in range(3)]
    for th in threads:
        th.start()
    arm.move_joints(Q)
    for th in threads:
        th.join(10)
    assert not failures and arm.transport.stats.retries == 0


def test_garbage_and_bad_frames_do_not_break_the_emulator(emulated_arm) -> None:
    arm, emu = emulated_arm()
    port = arm.transport._port
    port.write(b"\x00\xff\x01\x18\x02\x44\x01\x00\x00garbage\x01\x18")
    port.write(p.frame(b"Z")[:-1] + b"\x00")  # bad CRC
    arm.ping()
    assert emu.bad_frames >= 1
    arm.read_encoders()


def test_failed_segment_upload_is_not_retried_and_clears_the_buffers(emulated_arm) -> None:
    arm, emu = emulated_arm()
    respond, seen = emu.respond, []

    def corrupt_h(payload: bytes) -> bytes | None:
        reply = respond(payload)
        if payload[:1] == b"H" and reply:
            seen.append(payload)
            return reply[:-1] + bytes((reply[-1] ^ 1,))
        return reply

    arm.move_joints(Q)
    emu.respond = corrupt_h  # type: ignore[method-assign]
    with pytest.raises(BadCrc, match="after 1 try"):
        arm.follow_trajectory([0.5, 1.0], [Q + 0.05, Q + 0.1])
    assert len(seen) == 1  # a repeated H would replay the segment
    assert emu._hbuf == [] and not settle(arm).moving


def test_a_refusal_midway_stops_the_motors_already_started(emulated_arm) -> None:
    arm, emu = emulated_arm(time_scale=1.0)
    emu.motors[2].calibrated = False  # motor 3 refuses, motors 1 and 2 were already sent
    with pytest.raises(NotCalibrated, match="move"):
        arm.move_joints([2.0, 0.5, 0.0, 0.0, 0.0])
    settled = settle(arm)
    assert abs(settled.encoders[0] - MODEL.encoders_from_joints([2.0, 0.5, 0, 0, 0])[0]) > 1000
