"""The client side of the node conventions (docs/API.md, "Node conventions"): what every
client of a command node does the same way.

- `NodeClient`: commands as queries on ``cmd/<name>`` carrying a request `id` and this
  client's heartbeat id (`client`), answered through a `Pending`; the heartbeat thread
  (``{"client", "seq", "stamp"}`` on ``heartbeat`` every `heartbeat_period` s, seq
  increasing) that the node's watchdog follows; ``info``; the node's liveliness.
- `Pending`: a command sent and not yet answered (`done()` polls, `result(timeout)`
  waits).
- `Latest`: the latest JSON message of a stream (state, odometry), with listeners.

Each node's client (`hardware.katana.client.KatanaClient`,
`hardware.base.client.BaseClient`) subclasses `NodeClient` with its own result type
(any class with `from_json(raw, rid, command)` and `timeout(rid, command, error)`).
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any, ClassVar, Generic, Protocol, TypeVar

import zenoh

from .keys import NodeKeys

JSON = zenoh.Encoding.APPLICATION_JSON
REPLY_MARGIN = 10.0  # s beyond a command's own timeout before the query gives up
DEFAULT_TIMEOUT = 120.0  # s, a command's timeout when none is given


class Result(Protocol):
    """What `NodeClient` needs of a node's result type."""

    @classmethod
    def from_json(cls, raw: bytes, rid: str, command: str) -> Any: ...

    @classmethod
    def timeout(cls, rid: str, command: str, error: str) -> Any: ...


R = TypeVar("R")


class Pending(Generic[R]):
    """A command sent and not yet answered; `result_type` makes its "timeout" result."""

    result_type: ClassVar[type[Result]]

    def __init__(self, rid: str, command: str) -> None:
        self.id, self.command = rid, command
        self._event = threading.Event()
        self._result: R | None = None

    def _set(self, result: R) -> None:
        if self._result is None:
            self._result = result
            self._event.set()

    def done(self) -> bool:
        return self._event.is_set()

    def result(self, timeout: float | None = None) -> R:
        """The answer; status "timeout" if none came within `timeout` s."""
        if not self._event.wait(timeout):
            return self.result_type.timeout(self.id, self.command, "no answer yet")
        assert self._result is not None
        return self._result


class Latest:
    """The latest JSON message of one stream; `on_sample` is its subscriber callback.
    A message that is not JSON is ignored."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._msg: dict[str, Any] | None = None
        self._event = threading.Event()
        self._listeners: list[Callable[[dict[str, Any]], None]] = []

    def on_sample(self, sample: zenoh.Sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self._msg = msg
            listeners = list(self._listeners)
        self._event.set()
        for listener in listeners:
            listener(msg)

    def get(self, timeout: float) -> dict[str, Any] | None:
        """The latest message, waiting up to `timeout` s for the first; None if none."""
        self._event.wait(timeout)
        with self._lock:
            return self._msg

    def listen(self, listener: Callable[[dict[str, Any]], None]) -> None:
        """Call `listener(message)` on every later message (in Zenoh's thread)."""
        with self._lock:
            self._listeners.append(listener)


class NodeClient(Generic[R]):
    """Commands, heartbeat, info and liveliness of one robot's node on an open Zenoh
    session; `heartbeat_period` s between beats, none with `heartbeat=False` (a viewer).
    A subclass sets `keys_type` (its `NodeKeys`), `pending_type` (its `Pending` with its
    result type), `no_reply` (the error when the query closes unanswered) and
    `heartbeat_name` (the thread's name), and declares its streams in `_declare()`."""

    keys_type: ClassVar[type[NodeKeys]]
    pending_type: ClassVar[type[Pending[Any]]]
    no_reply: ClassVar[str] = "no reply"
    heartbeat_name: ClassVar[str] = "node-heartbeat"

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        heartbeat_period: float = 0.2,
        heartbeat: bool = True,
    ) -> None:
        self.session, self.keys = session, self.keys_type(robot)  # a bad name fails here
        self.client_id = uuid.uuid4().hex
        self._entities: list[Any] = []  # undeclared by close()
        self._hb_stop = threading.Event()
        self._hb_sent = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self._declare()
        if heartbeat:
            self._hb_thread = threading.Thread(
                target=self._beat, args=(heartbeat_period,), daemon=True, name=self.heartbeat_name
            )
            self._hb_thread.start()

    def _declare(self) -> None:
        """Declare the subclass's subscribers and publishers (before the heartbeat)."""

    def _stream(self, key: str) -> Latest:
        """Subscribe to the JSON stream on `key` (undeclared by close())."""
        latest = Latest()
        self._entities.append(self.session.declare_subscriber(key, latest.on_sample))
        return latest

    def close(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=2.0)
        for entity in self._entities:
            entity.undeclare()

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- queries ---------------------------------------------------------------------

    def info(self, timeout: float = 2.0) -> dict[str, Any] | None:
        """The node's info reply (JSON), None if it did not answer within `timeout` s."""
        for reply in self.session.get(self.keys.info, timeout=timeout):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        return None

    def alive(self, timeout: float = 1.0) -> bool:
        """Whether the node's liveliness token is present."""
        replies = self.session.liveliness().get(self.keys.alive, timeout=timeout)
        return any(r.ok is not None for r in replies)

    def watch_alive(self, callback: Callable[[bool], None]) -> Any:
        """Call `callback(True/False)` as the node appears / disappears; returns the
        subscriber (undeclare it to stop)."""
        return self.session.liveliness().declare_subscriber(
            self.keys.alive, lambda s: callback(s.kind == zenoh.SampleKind.PUT), history=True
        )

    # ---- commands --------------------------------------------------------------------

    def send_async(
        self, command: str, payload: dict[str, Any] | None = None, timeout: float | None = None
    ) -> Any:
        """Send `command` (one of the node's COMMANDS) with `payload` (its `id` made up
        when absent, this client's id as `client`, `timeout` s when given); returns the
        pending command at once."""
        body = dict(payload or {})
        rid = str(body.setdefault("id", uuid.uuid4().hex))
        body.setdefault("client", self.client_id)
        if timeout is not None:
            body["timeout"] = timeout
        pending = self.pending_type(rid, command)
        result_type = self.pending_type.result_type
        if self._hb_thread is not None:
            self._hb_sent.wait(1.0)  # the node wants a heartbeat before the first motion

        def on_reply(reply: zenoh.Reply) -> None:
            ok = reply.ok
            raw = ok.payload.to_bytes() if ok is not None else reply.err.payload.to_bytes()
            pending._set(result_type.from_json(raw, rid, command))

        def on_done() -> None:  # the query closed: no (more) replies will come
            pending._set(result_type.timeout(rid, command, self.no_reply))

        self.session.get(
            self.keys.cmd(command),
            zenoh.handlers.Callback(on_reply, on_done),
            payload=json.dumps(body),
            encoding=JSON,
            timeout=(timeout or DEFAULT_TIMEOUT) + REPLY_MARGIN,
        )
        return pending

    def send(
        self, command: str, payload: dict[str, Any] | None = None, timeout: float | None = None
    ) -> Any:
        """Send and wait for the answer."""
        pending = self.send_async(command, payload, timeout)
        return pending.result((timeout or DEFAULT_TIMEOUT) + 2 * REPLY_MARGIN)

    # ---- heartbeat -------------------------------------------------------------------

    def _beat(self, period: float) -> None:
        pub = self.session.declare_publisher(self.keys.heartbeat, encoding=JSON)
        seq = 0
        try:
            while not self._hb_stop.is_set():
                pub.put(json.dumps({"client": self.client_id, "seq": seq, "stamp": time.time()}))
                self._hb_sent.set()
                seq += 1
                self._hb_stop.wait(period)
        except zenoh.ZError:
            pass  # the session closed
        finally:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
