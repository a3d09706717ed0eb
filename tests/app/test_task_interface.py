"""The task interface against a real daemon and the real arm node on the emulator: bad
payloads of every kind, duplicate id, second task while busy, cancel during stages, the
latched e-stop, status / state / pose / tree publications."""

from __future__ import annotations

import json

import pytest

from app.harness import wait_until

GOOD = {"id": "req-1", "object": {"position": [0.32, 0.0, 0.08]}, "place": None}


def _with(**changes):
    body = json.loads(json.dumps(GOOD))
    for path, value in changes.items():
        node = body
        keys = path.split("__")
        for k in keys[:-1]:
            node = node[k]
        if value is KeyError:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return json.dumps(body)


BAD = {
    "not-json": (b"{not json", "payload"),
    "not-utf8": (b"\xff\xfe{}", "payload"),
    "array": (b"[1, 2, 3]", "payload"),
    "empty": (b"", "id"),
    "missing-id": (_with(id=KeyError), "id"),
    "id-number": (_with(id=12), "id"),
    "id-empty": (_with(id=""), "id"),
    "id-too-long": (_with(id="x" * 65), "id"),
    "id-control-char": (_with(id="a\nb"), "id"),
    "missing-object": (_with(object=KeyError), "object"),
    "object-not-dict": (_with(object=[1, 2, 3]), "object"),
    "missing-position": (_with(object={"where": [1, 2, 3]}), "object.position"),
    "position-short": (_with(object__position=[0.3, 0.0]), "object.position"),
    "position-strings": (_with(object__position=["0.3", "0", "0.1"]), "object.position"),
    "position-bool": (_with(object__position=[True, 0.0, 0.1]), "object.position"),
    "position-nan": (b'{"id": "a", "object": {"position": [NaN, 0, 0.1]}}', "payload"),
    "position-inf": (b'{"id": "a", "object": {"position": [Infinity, 0, 0.1]}}', "payload"),
    "position-huge": (_with(object__position=[1e400, 0, 0.1]), "payload"),
    "place-bad": (_with(place={"position": [0.1, "x", 0.1]}), "place.position"),
    "place-not-dict": (_with(place=5), "place"),
    "unknown-field": (_with(speed=3), "speed"),
    "deep": (b'{"id": "a", "object": ' + b"[" * 50 + b"]" * 50 + b"}", "payload"),
    "oversized": (b'{"id": "a", "pad": "' + b"x" * (5 * 1024 * 1024) + b'"}', "payload"),
    "model-bad": (_with(object__model={"points": [[0, 0, 0]], "normals": [[0, 0]]}),
                  "object.model.normals"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_pick_payloads_are_rejected_naming_the_field(idle, name):
    raw, field = BAD[name]
    ok, reply = idle.client.query(idle.client.keys.pick, raw)
    assert not ok
    assert reply["state"] == "rejected" and reply["error"] == "bad_request"
    assert reply["field"] == field, reply
    assert reply["message"].startswith(field)
    assert idle.state()["mode"] == "idle"  # nothing accepted, nothing moves


@pytest.mark.parametrize("raw,field", [(b"nope", "payload"), (b"{}", "task"),
                                       (b'{"task": 7}', "task")])
def test_bad_cancel_payloads(idle, raw, field):
    ok, reply = idle.client.query(idle.client.keys.cancel, raw)
    assert not ok and reply["error"] == "bad_request" and reply["field"] == field


@pytest.mark.parametrize("raw,field", [(b"{}", "engage"), (b'{"engage": "yes"}', "engage"),
                                       (b'{"engage": 1}', "engage"), (b"[]", "payload")])
def test_bad_estop_payloads_change_nothing(idle, raw, field):
    ok, reply = idle.client.query(idle.client.keys.estop, raw)
    assert not ok and reply["error"] == "bad_request" and reply["field"] == field
    assert reply["engaged"] is False and idle.state()["mode"] == "idle"


def test_out_of_workspace_is_rejected(idle):
    ok, reply = idle.client.pick((2.0, 0.0, 0.1), rid="far")
    assert not ok and reply["error"] == "out_of_workspace" and reply["id"] == "far"
    ok, reply = idle.client.pick((0.3, 0.0, 0.1), (0.3, 0.0, 9.0), rid="high-place")
    assert not ok and reply["error"] == "out_of_workspace"


def test_duplicate_id_returns_the_same_task_and_busy_rejects_a_second(idle):
    ok, first = idle.pick("dup-1")
    assert ok and first["state"] == "accepted"
    ok, again = idle.pick("dup-1")
    assert ok and again["task"] == first["task"] and again.get("duplicate") is True
    ok, other = idle.pick("dup-2")
    assert not ok and other["error"] == "busy" and other["id"] == "dup-2"
    ok, reply = idle.client.cancel(first["task"])
    assert ok and reply == {"task": first["task"], "state": "canceled"}
    ok, reply = idle.client.cancel(first["task"])  # idempotent: the final state
    assert ok and reply["state"] == "canceled"
    ok, again = idle.pick("dup-1")  # still the same (finished) task
    assert ok and again["task"] == first["task"]


def test_cancel_of_an_unknown_task(idle):
    ok, reply = idle.client.cancel("t-nothing")
    assert not ok and reply["error"] == "unknown_task"


@pytest.mark.parametrize("stage", ["plan", "approach", "grasp"])
def test_cancel_during_a_stage_stops_the_arm(idle, stage):
    ok, reply = idle.pick()
    assert ok
    task = reply["task"]
    idle.wait_stage(task, stage)
    ok, reply = idle.client.cancel(task)
    assert ok and reply["state"] == "canceled"
    final = idle.wait_final(task)
    assert final["state"] == "canceled" and final["error"] is None
    idle.arm_still()
    assert idle.state()["mode"] == "idle"


def test_estop_latches_aborts_and_releases(idle):
    ok, reply = idle.pick()
    task = reply["task"]
    idle.wait_stage(task, "approach")
    ok, reply = idle.client.estop(True)
    assert ok and reply == {"engaged": True}
    final = idle.wait_final(task, 10.0)
    assert final["state"] == "aborted" and final["error"] == "estop"
    idle.arm_still()
    assert idle.wait_mode("estop")["estop"] is True
    ok, reply = idle.pick("during-estop")
    assert not ok and reply["error"] == "estop"
    ok, reply = idle.client.estop(True)  # engaging twice: still latched
    assert ok and reply["engaged"] is True
    ok, reply = idle.client.estop(False)
    assert ok and reply == {"engaged": False}
    idle.wait_mode("idle")
    ok, reply = idle.pick("after-release")
    assert ok
    idle.wait_stage(reply["task"], "approach")  # the arm moves again after the release
    idle.client.cancel(reply["task"])


def test_status_state_pose_and_tree_are_published(idle):
    ok, reply = idle.pick()
    task = reply["task"]
    status = idle.client.next_sample(idle.client.keys.status(task), 5.0)
    assert set(status) >= {"task", "state", "stage", "progress", "message", "error", "stamp"}
    assert 0.0 <= status["progress"] <= 1.0
    state = idle.state()
    assert state["mode"] == "busy" and state["task"] == task and state["drivers"]["arm"]
    pose = idle.client.next_sample(idle.client.keys.pose, 5.0)
    assert len(pose["covariance"]) == 9 and {"x", "y", "theta", "stamp"} <= set(pose)
    tree = wait_until(lambda: (t := idle.client.query(idle.client.keys.tree, {})[1])["task"]
                      == task and t, 10.0, "tree snapshot")
    assert "E-stop released?" in tree["text"] and tree["nodes"][0]["depth"] == 0
    assert any(n["name"] == "Re-plan without the failed grasp" for n in tree["nodes"])
    model = idle.client.next_sample(idle.client.keys.model(task), 20.0)
    assert model["task"] == task and 0 < len(model["points"]) <= 2000
    idle.client.cancel(task)
    ok, history = idle.client.query(idle.client.keys.history, {"limit": 5})
    assert ok and history["tasks"][0]["task"] == task and len(history["tasks"]) <= 5
    assert history["tasks"][0]["state"] == "canceled" and history["tasks"][0]["finished"]
    ok, bad = idle.client.query(idle.client.keys.history, {"limit": "all"})
    assert not ok and bad["field"] == "limit"
    ok, where = idle.client.query(idle.client.keys.map, {})
    assert ok and where["frame"] == "map" and "table" in where
