"""The base emulator on its own clock (manual stepping, no wall-clock waits), spoken to
with the driver's codec as an independent client: session, SIP rate, watchdog, bad
checksums, oversize counts, limits, MOVE / HEAD, faults, the in-process API."""

from __future__ import annotations

import math

import pytest

from hardware.base import codec
from hardware.base.codec import Cmd, PacketReader
from sim_stubs.base import NO_DRIFT, Faults, PioneerEmulator
from sim_stubs.base.__main__ import main as emulator_main


class Client:
    """Bytes in and out of an emulator stepped by hand."""

    def __init__(self, emu: PioneerEmulator) -> None:
        self.emu, self.reader, self.packets = emu, PacketReader(), []
        emu.attach(lambda data: self.packets.extend(self.reader.feed(data)))

    def send(self, *packets: bytes) -> None:
        for p in packets:
            self.emu.feed(p)

    def take(self) -> list[tuple[int, bytes]]:
        out, self.packets[:] = list(self.packets), []
        return out

    def sips(self) -> list[codec.Sip]:
        return [codec.parse_sip(p, d) for p, d in self.take() if p in codec.SIP_IDS]

    def connect(self) -> None:
        for pid in (Cmd.SYNC0, Cmd.SYNC1, Cmd.SYNC2):
            self.send(codec.frame(pid))
        replies = self.take()
        assert [p for p, _ in replies] == [0, 1, 2]
        assert codec.parse_identity(replies[2][1]).subclass == "p3dx"
        self.send(codec.frame(Cmd.OPEN), codec.command(Cmd.ENABLE, 1))


@pytest.fixture
def emu():
    e = PioneerEmulator(drift=NO_DRIFT, realtime=False)
    yield e
    e.close()


def test_sips_every_100_ms_only_after_open(emu: PioneerEmulator) -> None:
    c = Client(emu)
    emu.step(1.0)
    assert c.take() == []
    c.connect()
    emu.step(1.0)
    assert len(c.sips()) in (10, 11)


def test_velocity_with_acceleration_limits_and_odometry(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.VEL, 300))
    emu.step(0.5)
    v, _ = emu.velocity()
    assert v == pytest.approx(0.15, abs=0.011)  # 300 mm/s² default acceleration
    for _ in range(10):
        emu.step(0.4)
        c.send(codec.frame(Cmd.PULSE))
    assert emu.velocity()[0] == pytest.approx(0.3)
    sip = c.sips()[-1]
    x_mm = sip.xpos * 0.485
    assert x_mm / 1000 == pytest.approx(emu.odometry_pose()[0], abs=0.031)  # ≤ 1 SIP old
    assert emu.true_pose()[0] == pytest.approx(emu.odometry_pose()[0], abs=1e-9)  # no drift


def test_watchdog_stops_after_two_seconds_and_resumes(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.VEL, 200))
    emu.step(1.9)
    assert emu.velocity()[0] > 0.19 and not emu.halted
    emu.step(0.2)
    assert emu.halted and emu.stats.watchdog_trips == 1
    emu.step(1.0)
    assert emu.velocity()[0] == 0.0
    c.send(codec.frame(Cmd.PULSE))
    emu.step(1.0)
    assert not emu.halted and emu.velocity()[0] > 0.1


def test_move_survives_pulse_keepalive_and_watchdog_halt(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.MOVE, 500))
    for _ in range(4):
        emu.step(0.5)
        c.send(codec.frame(Cmd.PULSE))
    emu.step(3.0)  # silence: halted part-way
    assert emu.halted
    part = emu.odometry_pose()[0]
    assert 0.05 < part < 0.5
    for _ in range(20):
        c.send(codec.frame(Cmd.PULSE))
        emu.step(0.5)
    assert emu.odometry_pose()[0] == pytest.approx(0.5, abs=0.002)
    assert c.sips()[-1].moving is False


def test_head_and_rvel_limits(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.HEAD, 90))
    for _ in range(10):
        emu.step(0.5)
        c.send(codec.frame(Cmd.PULSE))
    assert emu.odometry_pose()[2] == pytest.approx(math.pi / 2, abs=math.radians(1))
    c.send(codec.command(Cmd.RVEL, 1000), codec.command(Cmd.VEL, 5000))
    for _ in range(10):
        emu.step(0.5)
        c.send(codec.frame(Cmd.PULSE))
    v, w = emu.velocity()
    assert v == pytest.approx(1.5) and w == pytest.approx(math.radians(300))  # CONFIG maxima


def test_head_and_move_replace_the_velocity_set_points(emu: PioneerEmulator) -> None:
    """Seen with ARIA: RVEL 30, then HEAD 90 must not resume turning at 30 deg/s once
    the heading is reached (nor VEL resume after a MOVE)."""
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.RVEL, 30), codec.command(Cmd.VEL, 200))
    emu.step(1.0)
    c.send(codec.command(Cmd.HEAD, 90), codec.command(Cmd.MOVE, 100))
    for _ in range(12):
        emu.step(0.5)
        c.send(codec.frame(Cmd.PULSE))
    assert emu.velocity() == (0.0, 0.0)
    assert emu.odometry_pose()[2] == pytest.approx(math.pi / 2, abs=math.radians(1))


def test_bad_checksum_and_oversize_count_ignored(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    bad = bytearray(codec.command(Cmd.VEL, 400))
    bad[-1] ^= 0x10
    c.send(bytes(bad), b"\xfa\xfb\xcd" + bytes(205))
    emu.step(1.0)
    assert emu.velocity()[0] == 0.0
    assert emu.stats.bad_checksums == 1 and emu.stats.oversize == 1


def test_stale_session_answers_with_sips_until_close(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    emu.step(0.3)
    c.take()
    c.send(codec.frame(Cmd.SYNC0))
    emu.step(0.2)
    assert {p for p, _ in c.take()} <= codec.SIP_IDS  # no echo: a session is open
    c.send(codec.frame(Cmd.CLOSE), codec.frame(Cmd.SYNC0))
    assert [p for p, _ in c.take()] == [0]


def test_config_packet_is_whole(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    c.send(codec.frame(Cmd.CONFIG))
    [(pid, data)] = [p for p in c.take() if p[0] == codec.CONFIG_ID]
    cfg = codec.parse_config(data)
    assert (cfg.subclass, cfg.trans_vel_top, cfg.rot_vel_top) == ("p3dx", 2200, 500)
    assert (cfg.trans_vel_max, cfg.watchdog_ms, cfg.sip_cycle_ms) == (1500, 2000, 100)
    assert cfg.firmware
    c.send(codec.command(Cmd.SETV, 800))
    c.send(codec.frame(Cmd.CONFIG))
    [(_, data)] = [p for p in c.take() if p[0] == codec.CONFIG_ID]
    assert codec.parse_config(data).trans_vel_max == 800


def test_stall_fault_sets_bits_and_stops_wheels() -> None:
    emu = PioneerEmulator(realtime=False, faults=Faults(stall_at=1.0, stall_for=1.0))
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.VEL, 200))
    emu.step(1.2)
    c.send(codec.frame(Cmd.PULSE))
    assert emu.velocity() == (0.0, 0.0) and emu.stalled()
    assert c.sips()[-1].left_stalled
    emu.step(1.0)
    c.send(codec.frame(Cmd.PULSE))
    emu.step(0.5)
    assert not emu.stalled() and emu.velocity()[0] > 0
    assert not c.sips()[-1].left_stalled
    emu.close()


def test_silence_fault_stops_sips_and_reactions() -> None:
    emu = PioneerEmulator(realtime=False, faults=Faults(silence_at=0.5, silence_for=2.0))
    c = Client(emu)
    c.connect()
    emu.step(0.6)
    c.take()
    c.send(codec.command(Cmd.VEL, 300))
    emu.step(1.0)
    assert c.take() == [] and emu.velocity()[0] == 0.0
    emu.step(1.5)
    assert len(c.sips()) >= 4  # back, session still open


def test_close_and_set_true_pose_api(emu: PioneerEmulator) -> None:
    emu.set_true_pose(1.0, 2.0, 3.0)
    assert emu.true_pose() == (1.0, 2.0, 3.0)
    assert emu.odometry_pose() == (0.0, 0.0, 0.0)
    c = Client(emu)
    c.connect()
    c.send(codec.command(Cmd.VEL, 100))
    emu.step(0.5)
    c.send(codec.command(Cmd.ENABLE, 0), codec.frame(Cmd.CLOSE))
    assert not emu.session_open and not emu.motors_enabled and emu.velocity() == (0.0, 0.0)
    assert emu.now() == pytest.approx(0.5)


def test_drift_is_seeded_and_reproducible() -> None:
    poses = []
    for seed in (3, 3, 4):
        e = PioneerEmulator(seed=seed, realtime=False)
        e.set_velocity(0.4, 0.0)
        e.step(5.0)
        poses.append((e.odometry_pose(), e.true_pose()))
        e.close()
    assert poses[0] == poses[1] and poses[0][0] != poses[2][0]
    assert poses[0][0] != poses[0][1]  # odometry drifts from the truth


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--pty", "--stall-at", "1"], "--stall-for"),
        (["--pty", "--time-scale", "0"], "time-scale"),
        (["--pty", "--silence-for", "1"], "--silence-at"),
        (["--tcp", "70000"], "port"),
        (["--pty", "--stall-at", "x", "--stall-for", "1"], "number"),
    ],
)
def test_cli_rejects_bad_flags(argv: list[str], word: str, capsys) -> None:
    with pytest.raises(SystemExit) as e:
        emulator_main(argv)
    assert e.value.code == 2
    assert word in capsys.readouterr().err


def test_vel2_wheel_velocities(emu: PioneerEmulator) -> None:
    c = Client(emu)
    c.connect()
    left, right = -5, 10  # × 20 mm/s, signed bytes: high byte left, low byte right
    raw = ((left & 0xFF) << 8) | (right & 0xFF)
    c.send(codec.command(Cmd.VEL2, raw - 0x10000 if raw >= 0x8000 else raw))
    for _ in range(6):
        emu.step(0.5)
        c.send(codec.frame(Cmd.PULSE))
    v, w = emu.velocity()
    assert v == pytest.approx((left + right) * 0.01)
    assert w == pytest.approx((right - left) * 0.02 / 0.357)
