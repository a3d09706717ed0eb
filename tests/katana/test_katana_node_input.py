"""Bad input on the arm node's Zenoh interface (issue 7 §2): every case gets a named
rejection (reply_err with the field and a code), never a traceback, a thread death, a
silent acceptance or a hang; repeated ids return the recorded result; a flood of
queries is served from a bounded pool (the rest is `busy`)."""

from __future__ import annotations

import json
import threading
import time

import pytest
import zenoh

pytestmark = pytest.mark.timeout(120)
Q = [0.5, 1.0, 0.3, -0.2, 0.4]


def move_body(**kw) -> str:
    return json.dumps({"client": "tester", **kw})


@pytest.mark.parametrize(
    "payload, code, names",
    [
        (b"not json", "bad_request", "not JSON"),
        (b"[1, 2]", "bad_request", "must be a JSON object"),
        (move_body(joints=[0, 1, 0]), "bad_request", "joints: must have shape 5, got 3"),
        (move_body(joints=["0.5", 1, 0, 0, 0]), "bad_request", "joints: must be a list of finite"),
        (move_body(joints=[True, 1, 0, 0, 0]), "bad_request", "joints: must be a list of finite"),
        (move_body(joints=[0, 1, 0, 0, None]), "bad_request", "joints: must be a list of finite"),
        (move_body(), "bad_request", "joints: missing"),
        (b'{"client": "t", "joints": [0, 1, 0, 0, NaN]}', "bad_request", "NaN is not a JSON"),
        (move_body(joints=[0, 2.5, 0, 0, 0]), "out_of_range", "joint 2"),
        (move_body(joints=Q, timeout=-1), "bad_request", "timeout: -1 is outside (0, 3600]"),
        (move_body(joints=Q, timeout=True), "bad_request", "timeout: must be a finite number"),
        (move_body(joints=Q, timeout=1e9), "bad_request", "timeout: 1e+09 is outside"),
        (move_body(joints=Q, id="x" * 65), "bad_request", "id: must be 1–64 printable"),
        (move_body(joints=Q, id=17), "bad_request", "id: must be 1–64 printable"),
        (move_body(joints=Q, client=["a"]), "bad_request", "client: must be 1–64"),
        (json.dumps({"joints": Q}), "bad_request", "client: missing"),
        (b'{"joints": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "bad_request", "payload: "),
        (move_body(joints=Q, id="x" * 2_000_000), "bad_request", "payload: "),
    ],
)
def test_bad_move_payloads_are_rejected_by_name(node_rig, payload, code, names) -> None:
    rig = node_rig()
    ok, body = rig.get("move", payload)
    assert not ok and body["status"] == "rejected", body
    assert body["code"] == code and names in body["error"], body
    assert len(body["id"]) <= 64


@pytest.mark.parametrize(
    "command, payload, names",
    [
        ("gripper", {"action": "half"}, "action: must be one of open, close"),
        ("gripper", {"action": 1}, "action: must be one of"),
        ("motors", {"on": 1}, "on: must be true or false"),
        ("motors", {"on": "true"}, "on: must be true or false"),
        ("trajectory", {"times": [1e9], "points": [Q]}, "times: last waypoint at 1e+09 s"),
        ("trajectory", {"times": [1.0, 0.5], "points": [Q, Q]}, "times: must be ≥ 0 s"),
        ("trajectory", {"times": [1.0], "points": [Q, Q]}, "points: must have shape 1 × 5"),
        ("trajectory", {"times": list(range(1, 100)), "points": [Q] * 99}, "times: must hold"),
        ("trajectory", {"times": [1.0], "points": [["a"] * 5]}, "points: must be a list"),
    ],
)
def test_bad_payloads_of_other_commands(node_rig, command, payload, names) -> None:
    rig = node_rig()
    ok, body = rig.get(command, json.dumps({"client": "tester", **payload}))
    assert not ok and body["code"] == "bad_request" and names in body["error"], body


def test_the_node_still_serves_after_every_bad_input(node_rig) -> None:
    rig = node_rig()
    for raw in (b"\xff", b"[" * 50_000, b'{"joints": [true, 1, 0, 0, 0]}', b"{}"):
        assert not rig.get("move", raw)[0]
    client = rig.client()
    assert client.move(Q).ok
    assert client.state(timeout=5)["error"] is None


def test_a_repeated_id_returns_the_recorded_result_without_running_again(node_rig) -> None:
    rig = node_rig()
    client = rig.client()
    first = client.send("move", {"id": "move-A", "joints": Q})
    assert first.ok, first
    assert client.send("move", {"id": "move-B", "joints": [0.0, 0.5, 0.0, 0.0, 0.0]}).ok
    moved_to_b = rig.arm.read_encoders()
    again = client.send("move", {"id": "move-A", "joints": Q})
    assert again == first  # the same body: same id, status, duration, joints
    time.sleep(0.2)
    assert max(abs(a - b) for a, b in zip(rig.arm.read_encoders(), moved_to_b, strict=True)) <= 3
    other = client.send("gripper", {"id": "move-A", "action": "open"})
    assert other.status == "rejected" and other.code == "id_conflict"


def test_a_repeat_while_running_waits_for_the_same_result(node_rig) -> None:
    rig = node_rig(time_scale=3.0)
    client = rig.client()
    first = client.send_async("move", {"id": "slow", "joints": [1.5, 1.0, 0.0, 0.0, 0.0]})
    time.sleep(0.2)
    second = client.send_async("move", {"id": "slow", "joints": [1.5, 1.0, 0.0, 0.0, 0.0]})
    a, b = first.result(30), second.result(30)
    assert a.ok and a == b


def test_a_flood_of_queries_is_bounded_and_every_query_answered(node_rig) -> None:
    rig = node_rig()
    replies: list[tuple[bool, dict]] = []
    lock = threading.Lock()
    done = threading.Event()
    n = 1000

    def on_reply(reply: zenoh.Reply) -> None:
        ok = reply.ok is not None
        raw = reply.ok.payload.to_bytes() if ok else reply.err.payload.to_bytes()
        with lock:
            replies.append((ok, json.loads(raw)))
            if len(replies) == n:
                done.set()

    def ours() -> int:  # the node's own threads: pools, state loop, watchdog
        return sum(t.name.startswith(("katana-", "node-")) for t in threading.enumerate())

    before, ours_before = threading.active_count(), ours()
    peak, ours_peak = before, ours_before
    for i in range(n):
        rig.session.get(
            rig.keys.cmd("motors"),
            zenoh.handlers.Callback(on_reply, lambda: None),
            payload=json.dumps({"id": f"flood-{i}", "on": True}),
            timeout=60,
        )
        peak, ours_peak = max(peak, threading.active_count()), max(ours_peak, ours())
    deadline = time.monotonic() + 60
    while not done.wait(0.05):
        peak, ours_peak = max(peak, threading.active_count()), max(ours_peak, ours())
        assert time.monotonic() < deadline, f"only {len(replies)} of {n} queries answered"
    statuses = {body["status"] for _, body in replies}
    codes = [body["code"] for _, body in replies]
    assert statuses <= {"succeeded", "rejected"}, statuses
    assert codes.count("busy") > 0 and codes.count(None) > 0, codes[:20]
    assert all(not ok for ok, body in replies if body["code"] == "busy")
    # the node's fixed set (state loop, watchdog, 1 motion + 1 stop + 2 command workers)
    # and nothing more: no thread per query (Zenoh's own runtime threads are not counted)
    assert ours_peak == ours_before <= 8, (ours_before, ours_peak)
    assert peak < before + n // 2, (before, peak)


def test_concurrent_motions_one_runs_the_rest_are_busy(node_rig) -> None:
    rig = node_rig(time_scale=3.0)
    client = rig.client()
    pending = [
        client.send_async("move", {"joints": [1.5 - 0.1 * i, 1.0, 0.0, 0.0, 0.0]})
        for i in range(10)
    ]
    results = [p.result(60) for p in pending]
    assert sum(r.ok for r in results) >= 1
    busy = [r for r in results if r.code == "busy"]
    assert len(busy) >= 8 and all(r.status == "rejected" for r in busy)
