"""The shared node conventions (hardware.nodekit): strict payloads, bounded pools,
idempotency by id, per-client heartbeats and the Zenoh configuration."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common.payload import (
    BadRequest,
    decode_object,
    nesting_depth,
    number,
    numbers,
    validate_id,
)
from hardware.nodekit.commands import Begin, RequestLedger, WorkerPool
from hardware.nodekit.watchdog import Heartbeats, Watchdog
from hardware.nodekit.zenoh_config import (
    DEFAULT_ROUTER,
    SessionOptions,
    ZenohConfigError,
    build_config,
)

pytestmark = pytest.mark.timeout(60)


def test_deep_nesting_is_rejected_by_name_without_recursion() -> None:
    raw = b'{"joints": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    with pytest.raises(BadRequest) as e:
        decode_object(raw, max_bytes=1 << 20)
    assert e.value.field == "payload" and "nested 100001 deep" in e.value.message


def test_brackets_inside_strings_do_not_count_as_nesting() -> None:
    assert nesting_depth(b'{"a": "[[[[[[[[[[[[[[[[", "b": [1, [2]]}') == 3
    assert decode_object(b'{"id": "[[[[[[[[[[[[[[[[[[[[[[[[[[[["}')["id"].startswith("[[")


def test_oversized_payload_is_rejected_before_parsing() -> None:
    raw = json.dumps({"id": "x" * 2_000_000}).encode()
    with pytest.raises(BadRequest) as e:
        decode_object(raw)
    assert e.value.field == "payload" and f"{len(raw)} bytes" in e.value.message


@pytest.mark.parametrize(
    "raw, why",
    [
        (b"[1, 2]", "must be a JSON object, got list"),
        (b"\xff\xfe", "not UTF-8"),
        (b'{"a": ', "not JSON"),
        (b'{"a": NaN}', "NaN is not a JSON number"),
        (b'{"a": -Infinity}', "-Infinity is not a JSON number"),
    ],
)
def test_malformed_payloads_are_named(raw: bytes, why: str) -> None:
    with pytest.raises(BadRequest) as e:
        decode_object(raw)
    assert why in e.value.message


def test_empty_payload_is_the_empty_object() -> None:
    assert decode_object(b"") == {} and decode_object(None) == {}


@pytest.mark.parametrize("bad", [[True, 0, 0], ["1", 0, 0], [None, 0, 0], [{"a": 1}, 0, 0], "123"])
def test_numbers_accept_json_numbers_only(bad: object) -> None:
    with pytest.raises(BadRequest) as e:
        numbers({"q": bad}, "q", (3,))
    assert e.value.field == "q" and "finite JSON numbers" in e.value.message


def test_numbers_shape_and_values() -> None:
    a = numbers({"q": [1, 2.5, -3]}, "q", (3,))
    assert a is not None and a.dtype == float and a.tolist() == [1.0, 2.5, -3.0]
    with pytest.raises(BadRequest, match="must have shape 3, got 2"):
        numbers({"q": [1, 2]}, "q", (3,))
    with pytest.raises(BadRequest, match="shape K × 2, got 2 × 3"):
        numbers({"q": [[1, 2, 3], [4, 5, 6]]}, "q", (None, 2))
    assert numbers({}, "q", required=False) is None


def test_number_bounds_and_types() -> None:
    assert number({"t": 2}, "t", 0, 10) == 2.0
    for bad in (True, "2", [2]):
        with pytest.raises(BadRequest, match="must be a finite number"):
            number({"t": bad}, "t", 0, 10)
    with pytest.raises(BadRequest, match=r"1e\+09 is outside \(0, 3600\]"):
        number({"t": 1e9}, "t", 0, 3600)
    with pytest.raises(BadRequest, match="missing"):
        number({}, "t")
    assert number({}, "t", required=False) is None


@pytest.mark.parametrize("bad", ["", "x" * 65, "a\nb", "é", 17, None, True])
def test_ids_are_bounded_printable_strings(bad: object) -> None:
    with pytest.raises(BadRequest) as e:
        validate_id(bad)
    assert e.value.field == "id"


def test_valid_ids_pass() -> None:
    assert validate_id("x" * 64) == "x" * 64 and validate_id("move 1/2") == "move 1/2"


def test_pool_rejects_what_does_not_fit_and_survives_failing_jobs() -> None:
    pool = WorkerPool(workers=2, backlog=1)
    gate = threading.Event()
    done: list[int] = []
    accepted = [pool.submit(lambda i=i: (gate.wait(10), done.append(i))) for i in range(5)]
    assert accepted == [True, True, True, False, False]
    assert pool.submit(lambda: 1 / 0) is False
    gate.set()
    deadline = time.monotonic() + 10
    while len(done) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sorted(done) == [0, 1, 2]
    assert pool.submit(lambda: 1 / 0) is True  # a failing job does not end its worker
    ran = threading.Event()
    deadline = time.monotonic() + 10
    while not pool.submit(ran.set) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ran.wait(10)
    pool.close()


def test_ledger_runs_an_id_once_and_replays_its_result() -> None:
    ledger = RequestLedger(history=2)
    answers: list[tuple[dict, bool]] = []
    answer = lambda body, ok: answers.append((body, ok))  # noqa: E731
    assert ledger.begin("a", "move", answer) is Begin.NEW
    assert ledger.begin("a", "move", answer) is Begin.WAITING
    assert ledger.begin("a", "stop", answer) is Begin.CONFLICT
    ledger.finish("a", {"status": "succeeded"}, True)
    assert answers == [({"status": "succeeded"}, True)]  # the waiting repeat got it
    assert ledger.begin("a", "move", answer) is Begin.DONE
    assert answers[-1] == ({"status": "succeeded"}, True)
    for rid in ("b", "c"):
        assert ledger.begin(rid, "move", answer) is Begin.NEW
        ledger.finish(rid, {"status": rid}, True)
    assert ledger.begin("a", "move", answer) is Begin.NEW  # evicted: history of 2
    assert len(ledger) == 3


def test_ledger_forgets_an_unrecorded_result() -> None:
    ledger = RequestLedger()
    assert ledger.begin("a", "move", lambda b, o: None) is Begin.NEW
    ledger.finish("a", {"status": "rejected", "code": "busy"}, False, record=False)
    assert ledger.begin("a", "move", lambda b, o: None) is Begin.NEW


def test_heartbeats_need_an_increasing_sequence() -> None:
    hb = Heartbeats()
    assert hb.beat("a", 1, now=10.0) and not hb.beat("a", 1, now=11.0)
    assert not hb.beat("a", 0, now=11.0) and hb.age("a", now=12.0) == pytest.approx(2.0)
    assert hb.age("nobody") == float("inf")
    assert not hb.on_sample(b'{"client": "a", "seq": true}')
    assert not hb.on_sample(b"[" * 10_000)
    assert hb.on_sample(b'{"client": "a", "seq": 5}')


def test_watchdog_follows_the_bound_client_only() -> None:
    hb = Heartbeats()
    fired: list[str] = []
    dog = Watchdog(hb, timeout=1.0, on_silent=lambda c, s: fired.append(c))
    hb.beat("commander", 1, now=100.0)
    hb.beat("observer", 1, now=100.0)
    dog.bind("commander")
    hb.beat("observer", 2, now=101.5)  # someone else's beats do not count
    assert dog.check(now=100.5) is None and fired == []
    assert dog.check(now=101.6) == "commander" and fired == ["commander"]
    assert dog.check(now=102.0) is None and fired == ["commander"]  # once per binding
    assert dog.bound is None


def test_default_session_is_loopback_only() -> None:
    cfg = build_config(SessionOptions())
    assert json.loads(cfg.get_json("listen/endpoints")) == []
    assert json.loads(cfg.get_json("connect/endpoints")) == [DEFAULT_ROUTER]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_zenoh_config_file_is_used_and_endpoints_override_it(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(
        '{ // comment: JSON5\n mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:17001"]},\n'
        " scouting: {multicast: {enabled: false}}, transport: {auth: {usrpwd: "
        '{user: "arm", password: "secret"}}},}\n'
    )
    cfg = build_config(SessionOptions(config_file=f))
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:17001"]
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "arm"
    cfg = build_config(SessionOptions(listen=("tcp/127.0.0.1:17002",), config_file=f))
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:17002"]


def test_bad_zenoh_config_and_endpoints_are_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: ")
    with pytest.raises(ZenohConfigError, match="bad.json5 is not valid"):
        build_config(SessionOptions(config_file=bad))
    with pytest.raises(ZenohConfigError, match="does not exist"):
        build_config(SessionOptions(config_file=tmp_path / "missing.json5"))
    with pytest.raises(ZenohConfigError, match="must look like tcp/HOST:PORT"):
        build_config(SessionOptions(listen=("127.0.0.1:7447",)))


def test_default_session_opens_without_a_router() -> None:
    s = zenoh.open(build_config(SessionOptions()))
    try:
        assert str(s.zid())
    finally:
        s.close()


def test_numbers_returns_float_array() -> None:
    a = numbers({"p": [[0, 1], [2, 3]]}, "p", (None, 2))
    assert isinstance(a, np.ndarray) and a.shape == (2, 2)


def test_command_watchdog_needs_the_commanders_own_heartbeat() -> None:
    from hardware.nodekit.watchdog import CommandWatchdog

    fired: list[str] = []
    dog = CommandWatchdog(0.2, lambda client, silent_for: fired.append(client))
    assert not dog.link_alive(None)  # a motion must name its client
    assert not dog.link_alive("ghost")  # waits one timeout for a first beat, then says no
    dog.on_heartbeat(b'{"client": "cmdr", "seq": 1}')
    assert dog.link_alive("cmdr")
    off = CommandWatchdog(0.0, lambda c, s: None)
    assert off.link_alive(None) and not off.enabled


def test_open_session_names_a_bad_config_in_one_line(capsys) -> None:
    from hardware.nodekit.runtime import open_session

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", '["tcp/127.0.0.1:1"]')  # nothing listens there
    cfg.insert_json5("scouting/multicast/enabled", "false")
    assert open_session(cfg, "test node") is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("test node: cannot open the Zenoh session: ")
