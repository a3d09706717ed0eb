"""The real driver against the emulator running as its own process (its command line,
docs/interfaces.md) over a real pty: joint ↔ encoder numbers computed by hand from the 6M180
table (docs/katana.md), calibration, moves, trajectories, gripper, crash and recovery,
stop, and the named errors for silence, corrupted replies, refusals, a lost device and
out-of-range targets (error frames of either length: test_katana_protocol.py)."""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np
import pytest

from hardware.katana import protocol as p
from hardware.katana.arm import Katana
from hardware.katana.errors import (
    BadCrc,
    DeviceLost,
    DeviceTimeout,
    KatanaError,
    MotorCrashed,
    MoveAborted,
    MoveTimeout,
    NotCalibrated,
    TargetOutOfRange,
)
from hardware.katana.model import default_model

pytestmark = pytest.mark.timeout(60)
MODEL = default_model()
Q = [0.5, 1.0, 0.3, -0.2, 0.4]
# By hand from the 6M180 table: enc = encOffset − (KNI angle − angleOffset)·ticks/rev·dir/360°,
# KNI angle = ROS angle + 180° for motors 1, 3, 4, 5. E.g. motor 2: q = 1 rad = 57.2958°,
# −31000 − (57.2958 − 124.25)/360 · 94976 = −13336.0.
Q_ENCODERS = {1: 2271, 2: -13336, 3: 1674, 4: 16061, 5: 3349}
# And back: these encoders give these ROS angles (rad), e.g. motor 1: 6.65° − (0 − 31000)
# · 360°/51200 = 224.61° = 3.9202 rad, − π = 0.778744.
ENC = {1: 0, 2: -10000, 3: 10000, 4: 20000, 5: 5000}
ENC_JOINTS = [0.778744, 0.779306, 0.942634, -0.683405, 0.197440]
TABLE = [  # ticks/rev, encoder offset, angle offset (deg), direction, ROS shift by π
    (51200, 31000, 6.65, 1, True),
    (94976, -31000, 124.25, 1, False),
    (81408, -31000, 52.7, -1, True),
    (51200, 31000, 63.5, 1, True),
    (51200, 31000, 8.5, 1, True),
]
FAR = [2.5, 1.0, 0.0, 0.0, 0.0]  # far from the start: a long move for motor 1


def ros_by_hand(encoders) -> list[float]:
    """The ROS joint angles of five encoder values, straight from the table."""
    out = []
    for (ticks, enc0, ang0, sign, shift), e in zip(TABLE, encoders, strict=False):
        kni = math.radians(ang0) - (e - enc0) * 2 * math.pi / (ticks * sign)
        r = kni - (math.pi if shift else 0.0)
        out.append((r + math.pi) % (2 * math.pi) - math.pi)
    return out


def assert_still(arm: Katana, away_from: int | None = None) -> tuple[int, ...]:
    """Two reads 0.1 s apart agree (nothing moves); motor 1 stays away from `away_from`."""
    a = arm.read_encoders()
    time.sleep(0.1)
    b = arm.read_encoders()
    assert max(abs(x - y) for x, y in zip(a, b, strict=True)) <= 3, (a, b)
    if away_from is not None:
        assert abs(b[0] - away_from) > 1000, (b[0], away_from)
    return b


def test_joint_targets_are_the_hand_computed_encoders(emulator, katana) -> None:
    arm = katana(emulator().url)
    assert arm.move_joints(Q) == Q_ENCODERS
    enc = arm.read_encoders()
    for sid, want in Q_ENCODERS.items():
        assert abs(enc[sid - 1] - want) <= MODEL.move_tolerance, (sid, enc)


def test_joints_read_back_are_the_hand_computed_angles(emulator, katana) -> None:
    arm = katana(emulator().url)
    arm.move_encoders(ENC)
    state = arm.read_state()
    np.testing.assert_allclose(state.joints, ros_by_hand(state.encoders), atol=1e-9)
    # within the move tolerance of the targets: at most 100 ticks = 0.0124 rad (51200/rev)
    np.testing.assert_allclose(state.joints, ENC_JOINTS, atol=100 * 2 * math.pi / 51200)
    assert state.flags is not None and not state.moving


def test_info(emulator, katana) -> None:
    info = katana(emulator().url).info()
    assert info.firmware.count(".") == 1 and all(v.isdigit() for v in info.firmware.split("."))
    assert info.identification.strip()


@pytest.mark.parametrize("style", ["ok0", "error"])
def test_motion_before_calibration_is_refused_and_nothing_moves(emulator, katana, style) -> None:
    arm = katana(emulator("--refuse-style", style, calibrated=False).url)
    before = arm.read_encoders()
    with pytest.raises(NotCalibrated, match="the arm refused move") as info:
        arm.move_joints(Q)
    if style == "error":
        assert "firmware error" in str(info.value)
    assert_still(arm)
    assert arm.read_encoders() == before


def test_calibrate_400_then_move(emulator, katana) -> None:
    arm = katana(emulator(calibrated=False).url)
    arm.calibrate(timeout=60)
    flags = arm.read_flags()
    assert all(f in p.IDLE_FLAGS for f in flags), flags
    assert arm.move_joints(Q) == Q_ENCODERS


def test_calibrate_300_style_motor_by_motor(emulator, katana) -> None:
    arm = katana(
        emulator(calibrated=False).url, model=dataclasses.replace(MODEL, calibration="300")
    )
    arm.calibrate(timeout=60)
    park = [m.calibration_park for m in MODEL.motors]
    enc = arm.read_encoders()
    assert max(abs(e - k) for e, k in zip(enc, park, strict=True)) <= MODEL.move_tolerance
    assert arm.move_joints(Q) == Q_ENCODERS


@pytest.mark.parametrize("style", ["H", "G"])
def test_trajectory(emulator, katana, style: str) -> None:
    arm = katana(emulator().url, model=dataclasses.replace(MODEL, trajectory=style))
    arm.move_joints([0.0, 1.0, 0.0, 0.0, 0.0])
    points = np.array(
        [[0.2, 1.1, 0.2, -0.1, 0.1], [0.4, 1.2, 0.3, -0.2, 0.2], [0.3, 0.9, 0.1, 0.1, -0.1]]
    )
    plan = arm.follow_trajectory([0.8, 1.6, 2.6], points)
    assert len(plan.segments) == 3 and plan.total_time == pytest.approx(2.6)
    np.testing.assert_allclose(
        ros_by_hand(arm.read_encoders()), points[-1], atol=100 * 2 * math.pi / 51200
    )
    if style == "H":
        assert arm.read_flags()[:5] == (p.MSF_POLY_DONE,) * 5


def test_trajectory_checks_speed_before_sending(emulator, katana) -> None:
    arm = katana(emulator().url)
    sent = arm.transport.stats.exchanges
    with pytest.raises(TargetOutOfRange, match="speed limit|16-bit"):
        arm.follow_trajectory([0.05], [FAR])
    assert arm.transport.stats.exchanges == sent + 1  # only the read that gives the start


def test_gripper(emulator, katana) -> None:
    arm = katana(emulator().url)
    arm.gripper(close=True)
    assert abs(arm.read_encoders()[5] - MODEL.gripper.closed_encoder) <= MODEL.move_tolerance
    assert arm.read_state().gripper == pytest.approx(0.0, abs=0.01)
    arm.gripper(close=False)
    assert abs(arm.read_encoders()[5] - 31000) <= MODEL.move_tolerance  # open: 31000


def test_gripper_closing_on_an_object_succeeds_where_it_stopped(emulated_arm) -> None:
    arm, emu = emulated_arm()
    emu.block_motor(5, 5000)  # an object between the pads: the fingers stop at 5000
    arm.gripper(close=True, timeout=10.0)  # idle short of the closed target: closed on it
    assert arm.read_encoders()[5] == 5000
    emu.block_motor(5, None)
    arm.gripper(close=False, timeout=10.0)
    arm.gripper(close=True, timeout=10.0)  # nothing in the way: all the way
    assert abs(arm.read_encoders()[5] - MODEL.gripper.closed_encoder) <= MODEL.move_tolerance


def test_crash_and_recovery(emulator, katana) -> None:
    arm = katana(emulator("--crash-motor", "2", "--crash-after-move", "0.3").url)
    with pytest.raises(MotorCrashed) as info:
        arm.move_joints([0.0, 0.5, 0.0, 0.0, 0.0])
    assert info.value.motors == (2,)
    assert arm.read_flags()[1] == p.MSF_CRASHED
    with pytest.raises(MotorCrashed):  # a crashed arm refuses motion
        arm.move_joints(Q)
    assert arm.recover() == (2,)
    assert p.MSF_CRASHED not in arm.read_flags()
    arm.move_joints([0.0, 0.5, 0.0, 0.0, 0.0])


def test_silent_arm_gives_a_timeout(emulator, katana) -> None:
    arm = katana(emulator("--silence-after", "2").url, timeout=0.1)
    arm.ping()
    arm.read_encoders()
    with pytest.raises(DeviceTimeout, match="no reply to 'N' within 0.1 s.*after 3 tries"):
        arm.read_encoders()
    assert arm.transport.stats.retries == 2 and arm.transport.stats.failures == 1


def test_always_corrupt_crc_is_retried_then_named(emulator, katana) -> None:
    arm = katana(emulator("--corrupt-rate", "1.0").url)
    with pytest.raises(BadCrc, match="reply CRC .* does not match .*after 3 tries"):
        arm.read_encoders()
    assert arm.transport.stats.retries == 2


def test_out_of_range_target_is_refused_before_sending(emulator, katana) -> None:
    arm = katana(emulator().url)
    sent = arm.transport.stats.exchanges
    for bad in ([3.2, 1.0, 0, 0, 0], [0, -0.2, 0, 0, 0], [0, 1, 0, 0, np.nan], [0, 1, 0, 0]):
        with pytest.raises(TargetOutOfRange):
            arm.move_joints(bad)
    with pytest.raises(TargetOutOfRange, match="motor 6 encoder target 31001"):
        arm.move_encoders({6: 31001})
    assert arm.transport.stats.exchanges == sent


def test_stop_from_another_thread_aborts_the_move(emulator, katana, until) -> None:
    arm = katana(emulator(time_scale=2.0).url)
    target = arm.model.encoders_from_joints(FAR)[0]
    errors: list[BaseException] = []

    def move() -> None:
        try:
            arm.move_joints(FAR)
        except BaseException as e:  # noqa: BLE001 - collected for the assertion
            errors.append(e)

    th = threading.Thread(target=move)
    th.start()
    until(lambda: arm.read_state().moving, 10, "the move starts")
    report = arm.stop()
    th.join(10)
    assert not th.is_alive() and len(errors) == 1 and isinstance(errors[0], MoveAborted)
    assert report.rounds >= 1 and report.latency > 0
    assert_still(arm, away_from=target)


def test_move_timeout_stops_the_arm(emulator, katana) -> None:
    arm = katana(emulator(time_scale=1.0).url)
    target = arm.model.encoders_from_joints(FAR)[0]
    with pytest.raises(MoveTimeout, match="the arm was stopped"):
        arm.move_joints(FAR, timeout=0.1)
    assert_still(arm, away_from=target)


def test_concurrent_callers_never_interleave_frames(emulator, katana) -> None:
    arm = katana(emulator().url)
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
        th.join(20)
    assert not failures and arm.transport.stats.retries == 0


def test_a_lost_device_mid_move_is_named(emulator, katana, until) -> None:
    emu = emulator(time_scale=1.0)
    arm = katana(emu.url)
    errors: list[BaseException] = []

    def move() -> None:
        try:
            arm.move_joints(FAR)
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    th = threading.Thread(target=move)
    th.start()
    until(lambda: arm.read_state().moving, 10, "the move starts")
    emu.kill()
    th.join(20)
    assert not th.is_alive() and len(errors) == 1
    assert isinstance(errors[0], DeviceLost | DeviceTimeout), repr(errors[0])
    with pytest.raises(KatanaError):
        arm.read_encoders()
