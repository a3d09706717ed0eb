"""Faults: the arm's driver process killed mid-task (task aborted driver_down, new tasks
rejected until it is back), and the daemon killed mid-task and restarted on its journal
(the task ends aborted / daemon_restart, the arm is left stopped, new tasks accepted)."""

from __future__ import annotations

import signal
import time

from app import procs
from app.client import NoAnswer, TaskClient
from app.harness import (
    TARGET,
    EmulatedArm,
    RobotUnderTest,
    box_model,
    client_session,
    free_endpoint,
    wait_until,
)
from app.journal import Journal


def test_driver_killed_mid_task(tmp_path):
    robot = RobotUnderTest(tmp_path)
    try:
        ok, reply = robot.pick("kill-1")
        task = reply["task"]
        robot.wait_stage(task, "approach")
        robot.arm.kill_node()
        final = robot.wait_final(task, 15.0)
        assert final["state"] == "aborted" and final["error"] == "driver_down"
        state = robot.wait_mode("fault")
        assert state["drivers"]["arm"] is False and "arm" in state["faults"]
        ok, reply = robot.pick("while-down")
        assert not ok and reply["error"] == "driver_down"
        robot.arm.start_node()
        robot.wait_mode("idle", 40.0)
        ok, reply = robot.pick("after-back")
        assert ok
        robot.client.cancel(reply["task"])
    finally:
        robot.close()


def _daemon(config_path, journal):
    proc = procs.spawn("app", ["run", "--config", str(config_path), "--journal", str(journal)])
    procs.first_line(proc, "daemon", 30.0)
    return proc


def test_daemon_killed_mid_task_and_restarted(tmp_path):
    endpoint = free_endpoint()
    robot = "rj"
    config = tmp_path / "robot.toml"
    config.write_text(f'[robot]\nname = "{robot}"\n[zenoh]\nlisten = ["{endpoint}"]\n'
                      '[arm]\nmount = [0.10, 0.0, 0.237, 0.0]\n')
    journal = tmp_path / "journal.sqlite"
    arm = EmulatedArm(robot, endpoint, time_scale=3.0)
    daemon = _daemon(config, journal)
    session = client_session(endpoint)
    client = TaskClient(session, robot)
    try:
        wait_until(lambda: client.state()["mode"] == "idle", 40.0, "daemon idle")
        probe = box_model()
        ok, reply = client.pick(TARGET, model=probe, rid="before-kill")
        assert ok
        task = reply["task"]
        wait_until(lambda: client.status(task)[1]["stage"] == "approach", 60.0, "approach",
                   period=0.01)
        daemon.send_signal(signal.SIGKILL)
        daemon.wait(10.0)
        procs.stop(daemon)
        daemon = _daemon(config, journal)
        final = wait_until(lambda: _status(client, task), 30.0, "status after restart")
        assert final["state"] == "aborted" and final["error"] == "daemon_restart"
        assert "approach" in final["message"]
        wait_until(lambda: client.state()["mode"] == "idle", 40.0, "daemon idle again")
        ok, again = client.pick(TARGET, model=probe, rid="before-kill")
        assert ok and again["task"] == task  # the id is remembered across the restart
        ok, reply = client.pick(TARGET, model=probe, rid="after-restart")
        assert ok and reply["task"] != task
        client.cancel(reply["task"])
    finally:
        session.close()
        procs.stop(daemon)
        arm.close()
    rows = Journal(journal).transitions(task)
    assert [r["state"] for r in rows][-1] == "aborted"
    assert rows[0]["state"] == "accepted" and any(r["stage"] == "approach" for r in rows)


def _status(client, task):
    try:
        ok, msg = client.status(task, timeout=1.0)
    except NoAnswer:
        time.sleep(0.2)
        return None
    return msg if ok and msg["state"] == "aborted" else None


def test_journal_is_wal_and_recovers(tmp_path):
    j = Journal(tmp_path / "j.sqlite")
    assert j.journal_mode().lower() == "wal"
    j.create("t-1", "r-1", {"id": "r-1"})
    j.update("t-1", "executing", "plan", 0.3, "planning", None, True)
    j.create("t-2", "r-2", {"id": "r-2"})
    j.update("t-2", "succeeded", "home", 1.0, "done", None, True)
    j.close()
    j = Journal(tmp_path / "j.sqlite")
    rows = j.recover()
    assert [r["task"] for r in rows] == ["t-1"]
    assert rows[0]["state"] == "aborted" and rows[0]["error"] == "daemon_restart"
    assert j.by_task("t-2")["state"] == "succeeded"
    assert j.by_request("r-1")["task"] == "t-1"
    assert j.recover() == []


def test_hung_driver_is_down_and_comes_back(tmp_path):
    """A driver process that hangs (SIGSTOP: its liveliness token stays, its state stops)
    is down after `stale` s; the task aborts driver_down; SIGCONT brings it back."""
    robot = RobotUnderTest(tmp_path)
    try:
        ok, reply = robot.pick("hang-1")
        task = reply["task"]
        robot.wait_stage(task, "approach")
        robot.arm.node.send_signal(signal.SIGSTOP)
        try:
            final = robot.wait_final(task, 15.0)
            assert final["state"] == "aborted" and final["error"] == "driver_down"
            state = robot.wait_mode("fault")
            assert "old" in state["faults"]["arm"]  # "the arm node's state is … s old"
        finally:
            robot.arm.node.send_signal(signal.SIGCONT)
        robot.wait_mode("idle", 30.0)
    finally:
        robot.close()


def test_base_driver_killed_mid_task_stops_the_arm(tmp_path):
    robot = RobotUnderTest(tmp_path, base=True)
    try:
        ok, reply = robot.pick("base-kill")
        assert ok, reply
        task = reply["task"]
        robot.wait_stage(task, "approach", 90.0)
        robot.base.kill_node()
        final = robot.wait_final(task, 15.0)
        assert final["state"] == "aborted" and final["error"] == "driver_down"
        assert "base" in final["message"]
        robot.arm_still()
        state = robot.wait_mode("fault")
        assert state["drivers"] == {"arm": True, "base": False}
        ok, reply = robot.pick("no-base")
        assert not ok and reply["error"] == "driver_down"
    finally:
        robot.close()


def test_arm_device_lost_mid_task(tmp_path):
    """The arm's device goes away under a running node (the emulator process killed: the
    serial link is gone): the node reports the device error or stops publishing, the
    task aborts driver_down and new tasks are rejected."""
    robot = RobotUnderTest(tmp_path)
    try:
        ok, reply = robot.pick("lost-1")
        task = reply["task"]
        robot.wait_stage(task, "approach")
        robot.arm.emulator.kill()
        final = robot.wait_final(task, 20.0)
        assert final["state"] == "aborted" and final["error"] == "driver_down"
        state = robot.wait_mode("fault", 20.0)
        assert state["drivers"]["arm"] is False
        ok, reply = robot.pick("lost-2")
        assert not ok and reply["error"] == "driver_down"
    finally:
        robot.close()
