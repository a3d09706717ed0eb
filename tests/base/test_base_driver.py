"""The real driver against the emulator over a real pty: session, drive and odometry
against the emulator's own counters, the keep-alive, the watchdog when the client
freezes, stall, silence → error and reconnect (through the stale-session path),
corrupt SIPs, SETO, clamping."""

from __future__ import annotations

import math
import time

import pytest

from hardware.base import codec
from hardware.base.codec import Cmd
from hardware.base.driver import PioneerBase
from hardware.base.errors import LinkLost, NoAnswer
from hardware.base.transport import Link
from sim_stubs.base import NO_DRIFT, Faults, PioneerEmulator

from .conftest import wait_until

pytestmark = pytest.mark.timeout(60)


def test_session_identity_config_and_close(emulated_base) -> None:
    base, emu = emulated_base()
    assert base.identity is not None and base.identity.subclass == "p3dx"
    assert base.config is not None and base.config.trans_vel_max == 1500
    assert base.model.dist_conv == 0.485
    assert emu.session_open
    assert base.limits() == pytest.approx((1.5, math.radians(300)))
    base.close()
    assert not emu.session_open and not emu.motors_enabled


def test_drive_odometry_matches_the_emulators_counters(emulated_base) -> None:
    base, emu = emulated_base()
    base.motors(True)
    base.set_velocity(0.4, 0.3)
    wait_until(lambda: emu.now() > 8.0, 10, "8 emulated seconds")
    base.stop()
    wait_until(lambda: emu.velocity() == (0.0, 0.0), 10, "the base to stop")
    o = base.wait_odometry(base.wait_odometry().seq + 1, 2.0)
    ox, oy, oth = emu.odometry_pose()
    assert math.hypot(o.x - ox, o.y - oy) < 0.002  # SIP quantisation 0.485 mm
    assert abs(math.remainder(o.theta - oth, 2 * math.pi)) < 2 * math.pi / 4096
    assert math.hypot(o.x, o.y) > 1.0
    assert emu.stats.watchdog_trips == 0


def test_increments_compose_to_the_pose(emulated_base) -> None:
    from hardware.base.geometry import compose

    base, emu = emulated_base()
    samples = []
    base.add_listener(lambda o, s: samples.append(o))
    base.motors(True)
    base.set_velocity(0.3, -0.4)
    wait_until(lambda: len(samples) > 40, 10, "40 SIPs")
    pose = samples[0].pose
    for o in samples[1:41]:
        pose = compose(pose, o.delta)
    assert pose == pytest.approx(samples[40].pose, abs=1e-9)
    assert samples[40].v == pytest.approx(0.3, abs=0.01)
    assert samples[40].w == pytest.approx(math.radians(-23), abs=0.02)


def test_keepalive_holds_the_watchdog_off_during_a_10_s_drive(emulated_base) -> None:
    base, emu = emulated_base(time_scale=2.0)  # 1 s of wall time inside the watchdog
    base.motors(True)
    base.set_velocity(0.2, 0.0)
    wait_until(lambda: emu.now() > 11.0, 15, "11 emulated seconds")
    assert emu.stats.watchdog_trips == 0
    assert emu.velocity()[0] == pytest.approx(0.2)


def test_watchdog_stops_a_frozen_client() -> None:
    emu = PioneerEmulator(time_scale=5.0, drift=NO_DRIFT)
    link = Link(emu.serve_pty())
    try:
        for pid in (Cmd.SYNC0, Cmd.SYNC1, Cmd.SYNC2, Cmd.OPEN):
            link.write(codec.frame(pid))
            time.sleep(0.02)
        link.write(codec.command(Cmd.ENABLE, 1))
        link.write(codec.command(Cmd.VEL, 300))
        wait_until(lambda: emu.velocity()[0] > 0.1, 5, "motion")
        wait_until(lambda: emu.halted, 5, "the watchdog")  # the client says nothing more
        wait_until(lambda: emu.velocity()[0] == 0.0, 5, "the halt")
        assert emu.stats.watchdog_trips == 1
    finally:
        link.close()
        emu.close()


def test_velocity_clamped_to_the_limits(emulated_base) -> None:
    base, emu = emulated_base()
    base.motors(True)
    v, w = base.set_velocity(5.0, -20.0)
    assert v == pytest.approx(1.5) and w == pytest.approx(-math.radians(300))
    with pytest.raises(ValueError, match="finite"):
        base.set_velocity(float("nan"), 0.0)
    base.estop()
    wait_until(lambda: emu.velocity() == (0.0, 0.0), 5, "the e-stop")


def test_stall_reported(emulated_base) -> None:
    base, emu = emulated_base()
    base.motors(True)
    base.set_velocity(0.3, 0.0)
    emu.stall(True)
    wait_until(lambda: base.state().stalled, 5, "stall bits")
    assert base.state().left_stalled and base.state().right_stalled
    emu.stall(False)
    wait_until(lambda: not base.state().stalled, 5, "stall cleared")


def test_silence_named_then_reconnect_through_stale_session(emulated_base) -> None:
    base, emu = emulated_base(faults=Faults(silence_at=2.0, silence_for=6.0))
    base.motors(True)
    wait_until(lambda: not base.connected, 10, "the silence to be noticed")
    assert "no SIP" in (base.state().error or "")
    with pytest.raises(LinkLost):
        base.set_velocity(0.1, 0.0)
    wait_until(lambda: base.connected, 15, "the reconnect")
    st = base.state()
    assert st.reconnects == 1 and st.error is None
    assert emu.stats.closes >= 1  # the stale session was closed, then reopened
    assert emu.motors_enabled  # the motors as they were
    base.set_velocity(0.1, 0.0)


def test_corrupt_sips_dropped_and_odometry_stays_right(emulated_base) -> None:
    base, emu = emulated_base(faults=Faults(corrupt_rate=0.3), seed=2)
    base.motors(True)
    base.set_velocity(0.3, 0.1)
    wait_until(lambda: emu.stats.corrupted > 10, 10, "corrupt SIPs")
    assert base.state().bad_checksums > 0
    base.stop()
    wait_until(lambda: emu.velocity() == (0.0, 0.0), 5, "the stop")
    o = base.wait_odometry(base.wait_odometry().seq, 2.0)
    o = base.wait_odometry(o.seq, 2.0)
    assert math.hypot(o.x - emu.odometry_pose()[0], o.y - emu.odometry_pose()[1]) < 0.002


def test_seto_restarts_the_odom_frame(emulated_base) -> None:
    base, emu = emulated_base()
    base.motors(True)
    base.set_velocity(0.3, 0.0)
    wait_until(lambda: (base.odometry() or base.wait_odometry()).x > 0.2, 10, "some motion")
    base.stop()
    wait_until(lambda: emu.velocity() == (0.0, 0.0), 5, "the stop")
    base.reset_odometry()
    seq = base.wait_odometry().seq
    o = base.wait_odometry(seq + 3, 3.0)
    assert abs(o.x) < 1e-3 and abs(o.y) < 1e-3


def test_mute_robot_gives_no_answer() -> None:
    emu = PioneerEmulator(realtime=False)
    server_path = emu.serve_pty()
    emu.feed = lambda data: None  # type: ignore[method-assign]  # a robot that hears nothing
    try:
        with pytest.raises(NoAnswer, match="does not answer"):
            PioneerBase.open(server_path)
    finally:
        emu.close()


def test_odometry_unwraps_the_15_bit_counters(emulated_base) -> None:
    base, emu = emulated_base()
    emu.set_odometry_pose(15.75, -15.8, 0.0)  # XPOS wraps at 32768 × 0.485 mm = 15.89 m
    start = base.wait_odometry(base.wait_odometry().seq + 2, 2.0)
    assert start.x == pytest.approx(15.75 - 32768 * 0.485e-3, abs=1e-3)  # first read signed
    base.motors(True)
    base.set_velocity(0.5, 0.0)
    wait_until(lambda: emu.odometry_pose()[0] > 16.2, 10, "the wrap to be crossed")
    o = base.wait_odometry(base.wait_odometry().seq, 2.0)
    assert o.x - start.x == pytest.approx(emu.odometry_pose()[0] - 15.75, abs=0.05)
    assert max(abs(d) for d in o.delta[:2]) < 0.1  # no jump of a wrap in any increment


def test_driver_over_tcp_and_a_dropped_connection() -> None:
    """socket://, as MobileSim serves a base; the emulator closes the connection (a new
    client took over, here: a raw one that then leaves) and the driver reopens it."""
    import socket

    emu = PioneerEmulator(time_scale=5.0, drift=NO_DRIFT)
    port = emu.serve_tcp(0)
    base = PioneerBase.open(f"socket://127.0.0.1:{port}")
    try:
        assert base.identity is not None and base.identity.subclass == "p3dx"
        base.motors(True)
        base.set_velocity(0.2, 0.0)
        wait_until(lambda: emu.velocity()[0] > 0.1, 5, "motion over TCP")
        intruder = socket.create_connection(("127.0.0.1", port))  # replaces the driver's
        intruder.close()
        wait_until(lambda: not base.connected, 10, "the loss to be noticed")
        wait_until(lambda: base.connected, 20, "the reconnect over a reopened socket")
        assert base.state().reconnects >= 1
    finally:
        base.close()
        emu.close()


def test_dist_conv_of_the_subclass_the_robot_names() -> None:
    from sim_stubs.base import P3AT

    emu = PioneerEmulator(model=P3AT, time_scale=5.0, drift=NO_DRIFT)
    base = PioneerBase.open(emu.serve_pty())
    try:
        assert base.identity.subclass == "p3at" and base.model.dist_conv == 0.465
        assert base.limits()[0] <= 1.2
        emu.set_odometry_pose(1.0, 0.5, 0.25)
        o = base.wait_odometry(base.wait_odometry().seq + 2, 2.0)
        assert o.pose == pytest.approx((1.0, 0.5, 0.25), abs=1e-3)
    finally:
        base.close()
        emu.close()
