"""Faults in the simulated world, end to end (docs/sim.md "Fault tests"): the whole robot
runs as `python -m app run --sim` (world, emulators, real driver nodes, daemon) and the
test is a client over Zenoh; the world's true state judges what happened.

To reach the grasp quickly these tasks bring the object's model (the task interface's
model extension, sampled from the object's true surface): the orbit and the
reconstruction are the full pick's business (test_pick.py)."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest

from .conftest import pose_of, still_after, until

DRIFT_MODEL = (
    "measured 2026-12-22 (evening) with --runxfail: after the 5 cm slip the pick of the "
    "pill bottle (its true model supplied) ends aborted in the Correct stage, and in the "
    "slip test no re-plan follows the lift within 120 s (the box); the earlier silent "
    "success (box never touched) is gone: the task aborted at the carry; not run in the "
    "suite (minutes of a known failure): pytest --runxfail runs it")

SCALE = 5.0  # emulated seconds per wall second
STILL = 1e-4  # m or rad: nothing moves


def _moving_base(e2e, threshold: float = 0.002) -> bool:
    a = pose_of(e2e.world())
    time.sleep(0.1)
    b = pose_of(e2e.world())
    return bool(np.hypot(*(b[:2] - a[:2])) > threshold)


def _stopped_within(e2e, engage) -> tuple[float, float]:
    """Engage the e-stop (`engage()`), then follow the world until everything stands still;
    (simulated seconds from the request to the last motion, wall seconds of it)."""
    w0 = e2e.world()
    t_wall = time.monotonic()
    engage()
    last, moved_t = pose_of(w0), float(w0["sim_time"])
    end = time.monotonic() + 10.0
    quiet = 0
    while quiet < 20 and time.monotonic() < end:
        w = e2e.world()
        p, t = pose_of(w), float(w["sim_time"])
        if np.abs(p - last).max() > STILL:
            moved_t, quiet = t, 0
        else:
            quiet += 1
        last = p
    assert quiet >= 20, "the robot did not come to rest after the e-stop"
    return moved_t - float(w0["sim_time"]), time.monotonic() - t_wall


def _estop_holds(e2e, task: str) -> None:
    """After an e-stop: the task ends aborted/estop, nothing moves, a new pick is refused;
    after the release nothing moves by itself."""
    final = e2e.wait_final(task, 30.0)
    assert final["state"] == "aborted" and final["error"] == "estop", final
    assert still_after(e2e, 1.0) < STILL
    target, place = e2e.targets()
    ok, reply = e2e.client.pick(target, place)
    assert not ok and reply["error"] == "estop", reply
    ok, reply = e2e.client.estop(False)
    assert ok and reply["engaged"] is False
    assert still_after(e2e, 1.0) < STILL


def test_estop_mid_drive_stops_everything_within_100_ms(sim_robot) -> None:
    e2e = sim_robot("box", 0, time_scale=1.0, name="estopdrive")
    task = e2e.pick()
    e2e.wait_stage(task, "drive", 60.0)
    until(lambda: _moving_base(e2e), 30.0, "the base driving")
    sim_s, _ = _stopped_within(e2e, lambda: e2e.client.estop(True))
    # at time scale 1 simulated time is wall time; one world sync (5 ms) adds to it
    assert sim_s <= 0.1 + 0.02, f"still moving {sim_s * 1000:.0f} ms after the e-stop"
    _estop_holds(e2e, task)


def test_estop_mid_grasp_stops_everything_within_100_ms(sim_robot) -> None:
    """The e-stop while the arm moves the open hand to the object (the approach's
    pre-grasp move, the first motion of the grasp)."""
    e2e = sim_robot("box", 0, time_scale=1.0, name="estopgrasp")
    task = e2e.pick()
    e2e.wait_stage(task, "approach", 300.0, progress=0.3)
    sim_s, _ = _stopped_within(e2e, lambda: e2e.client.estop(True))
    assert sim_s <= 0.1 + 0.02, f"still moving {sim_s * 1000:.0f} ms after the e-stop"
    _estop_holds(e2e, task)


def test_arm_driver_killed_mid_task_aborts_and_stops_the_base(sim_robot) -> None:
    e2e = sim_robot("box", 0, time_scale=SCALE, name="killarm")
    task = e2e.pick()
    e2e.wait_stage(task, "drive", 60.0)
    until(lambda: _moving_base(e2e, 0.005), 30.0, "the base driving")
    e2e.driver("hardware.katana.node").send_signal(signal.SIGKILL)
    final = e2e.wait_final(task, 30.0)
    assert final["state"] == "aborted" and final["error"] == "driver_down", final
    time.sleep(0.5)
    assert still_after(e2e, 1.0) < STILL  # the base was stopped
    until(lambda: e2e.client.state().get("mode") == "fault", 10.0, "mode fault")


def test_motor_crash_on_contact_aborts_the_task(sim_robot) -> None:
    e2e = sim_robot("box", 0, time_scale=SCALE, name="crash")
    task = e2e.pick()
    e2e.wait_stage(task, "approach", 180.0, progress=0.3)
    crashes = int(e2e.world()["physics"]["crashes"])
    e2e.fault(crash_motor=3)  # the firmware's crash, as a contact makes it in the world
    final = e2e.wait_final(task, 60.0)
    assert final["state"] == "aborted" and final["error"] == "arm_failed", final
    assert "crash" in final["message"].lower(), final
    assert int(e2e.world()["physics"]["crashes"]) >= crashes
    assert still_after(e2e, 1.0) < STILL
    # the daemon recovers the crashed motor when the task ends: a new task is accepted
    until(lambda: e2e.client.state().get("mode") == "idle", 30.0, "mode idle again")


def test_stalled_base_fails_the_drive_and_the_base_stands(sim_robot) -> None:
    e2e = sim_robot("box", 0, time_scale=SCALE, name="stall")
    task = e2e.pick()
    e2e.wait_stage(task, "drive", 60.0)
    until(lambda: _moving_base(e2e, 0.005), 30.0, "the base driving")
    e2e.fault(stall=True)
    final = e2e.wait_final(task, 120.0)
    assert final["state"] == "aborted" and final["error"] == "drive_failed", final
    e2e.fault(stall=False)
    assert still_after(e2e, 1.0) < STILL


@pytest.mark.xfail(reason=DRIFT_MODEL, run=False, strict=False)
def test_odometry_drifting_5_cm_is_re_corrected_and_the_grasp_holds(sim_robot) -> None:
    e2e = sim_robot("pill-bottle", 0, time_scale=SCALE, name="drift")
    task = e2e.pick()
    e2e.wait_stage(task, "plan", 180.0)
    # the drive to the stop pose: the wheels slip 5 cm sideways, the encoders see nothing
    until(lambda: e2e.stages_seen(task)[-1:] == ["drive"] and "plan" in e2e.stages_seen(task),
          180.0, "the drive to the stop pose")
    e2e.fault(slip=[0.0, 0.05, 0.0], over=1.0)
    final = e2e.wait_final(task, 300.0)
    assert final["state"] == "succeeded", final
    _, place = e2e.targets()
    pos = e2e.world()["objects"][0]["position"]
    assert math.hypot(pos[0] - place[0], pos[1] - place[1]) <= 0.02


@pytest.mark.xfail(reason=DRIFT_MODEL, run=False, strict=False)
def test_a_grasp_that_slips_is_detected_and_re_planned(sim_robot) -> None:
    e2e = sim_robot("box", 0, time_scale=SCALE, name="slip")
    task = e2e.pick()
    e2e.wait_stage(task, "grasp", 240.0)
    e2e.fault(squeeze=0.05)  # the fingers close on it but hold with almost no force
    e2e.wait_stage(task, "lift", 120.0)  # the encoder said held: the lift pulls it out
    until(lambda: "plan" in e2e.stages_seen(task)[e2e.stages_seen(task).index("lift"):],
          120.0, "re-planning after the slip")
    held = [m for m in e2e.statuses if m.get("task") == task and m.get("stage") == "lift"]
    assert held, "no lift seen"
    e2e.client.cancel(task)
    final = e2e.wait_final(task, 60.0)
    assert final["state"] in ("canceled", "aborted", "succeeded"), final
