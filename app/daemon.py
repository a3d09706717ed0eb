"""The onboard daemon: ticks one task's pick tree at a fixed rate, serves the task
interface, publishes state / pose / task status / the tree, journals every task, and
keeps the robot safe (docs/app.md).

Threads: Zenoh callbacks only decode requests, engage the e-stop (gate + stop commands,
at once) and put events on a queue; the tick thread (`run`) drains the queue between
ticks, answers task requests, writes the blackboard and ticks the tree. Long work runs in
worker processes started by the behaviours, so the tick rate holds while planning.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import py_trees
import zenoh
from py_trees.common import Status

from behaviors.geometry import camera_pose, map_from_arm
from behaviors.task import PickTask
from behaviors.tree import Inputs, build_pick_tree
from common.payload import BadRequest, decode_object, number
from hardware.nodekit.zenoh_config import build_config

from . import requests as rq
from .config import DaemonConfig
from .gate import Gate
from .journal import FINAL, Journal
from .keys import TaskKeys
from .robot_io import RobotIO
from .snapshot import signature, snapshot

log = logging.getLogger("app.daemon")
JSON = zenoh.Encoding.APPLICATION_JSON
STATE_PERIOD, POSE_PERIOD, STATUS_PERIOD, TREE_PERIOD = 0.25, 0.1, 0.5, 0.2  # s


@dataclass
class Active:
    """The task being executed (tick thread only)."""

    task: str
    request: str
    tree: py_trees.trees.BehaviourTree
    inputs: Inputs
    state: str = "accepted"
    stage: str = "receive"
    progress: float = 0.0
    message: str = "accepted"
    error: str | None = None
    cancel: bool = False
    tree_sig: tuple[str, ...] = field(default_factory=tuple)
    model_sent: tuple[bool, Any] = (False, None)


def _dumps(obj: Any) -> str:
    return json.dumps(obj, separators=(",", ":"))


class Daemon:
    def __init__(self, config: DaemonConfig, session: zenoh.Session | None = None,
                 notes: tuple[str, ...] = ()) -> None:
        self.config, self.keys = config, TaskKeys(config.robot)
        self.gate = Gate(("arm", "base") if config.base else ("arm",))
        self.events: queue.Queue[tuple[Any, ...]] = queue.Queue()
        self.journal = Journal(config.journal)
        self.notes = notes
        self._own_session = session is None
        self.session = session
        self.active: Active | None = None
        self._alive: dict[str, bool] = {d: False for d in self.gate.health()}
        self._stopped_on_start: set[str] = set()
        self._lock = threading.Lock()  # guards the caches the callbacks read
        self._status: dict[str, dict[str, Any]] = {}
        self._tree: dict[str, Any] = {"task": None, "text": "", "nodes": []}
        self._last: dict[str, float] = {"state": 0.0, "pose": 0.0, "status": 0.0, "tree": 0.0}
        self._last_state: tuple[Any, ...] | None = None
        self.ticks: deque[float] = deque(maxlen=400)
        self._entities: list[Any] = []
        self.io: RobotIO | None = None

    # ---- lifecycle ---------------------------------------------------------------------

    def start(self) -> None:
        if self.session is None:
            self.session = zenoh.open(build_config(self.config.zenoh))
        s, k = self.session, self.keys
        self.io = RobotIO(s, self.config.robot, self.config.settings.arm_model, self.gate,
                          self.config.base, self.config.camera,
                          (self.config.workspace[0][:2], self.config.workspace[1][:2]),
                          self.config.base_pose)
        for row in self.journal.recover():
            log.warning("task %s aborted on restart (was in %s)", row["task"], row["stage"],
                        extra={"task": row["task"], "error": "daemon_restart"})
            self._cache_status(self._status_msg(row["task"], row["state"], row["stage"],
                                                row["progress"], row["message"], row["error"]))
        self._pubs = {name: s.declare_publisher(key, encoding=JSON) for name, key in
                      (("state", k.state), ("pose", k.pose), ("tree", k.tree))}
        self._pubs["image"] = s.declare_publisher(k.camera_image,
                                                  encoding=zenoh.Encoding.IMAGE_PNG)
        self._entities += list(self._pubs.values())
        self.io.on_frame = self._on_frame
        self._entities += [
            s.declare_queryable(k.pick, self._on_pick),
            s.declare_queryable(k.cancel, self._on_cancel),
            s.declare_queryable(k.estop, self._on_estop),
            s.declare_queryable(k.status_all, self._on_status),
            s.declare_queryable(k.tree, self._on_tree),
            s.declare_queryable(k.history, self._on_history),
            s.declare_queryable(k.map, self._on_map),
            s.declare_queryable(k.camera_view, self._on_view),
            self.io.arm.watch_alive(lambda ok: self.events.put(("alive", "arm", ok))),
        ]
        if self.io.base is not None:
            self._entities.append(
                self.io.base.watch_alive(lambda ok: self.events.put(("alive", "base", ok))))
        self._token = s.liveliness().declare_token(k.alive)
        for note in self.notes:
            log.warning(note)
        log.info("daemon for %s ticking at %g Hz", k.root, self.config.tick_hz)

    def close(self) -> None:
        if self.active is not None:
            self._finish("aborted", "daemon_stopped", "the daemon was stopped")
        if self.io is not None:
            self.io.stop_all()
        try:
            self._token.undeclare()
        except (AttributeError, zenoh.ZError):
            pass
        for ent in reversed(self._entities):
            try:
                ent.undeclare()
            except zenoh.ZError:
                pass
        if self.io is not None:
            self.io.close()
        if self._own_session and self.session is not None:
            self.session.close()
        self.journal.close()

    def run(self, stop: threading.Event) -> None:
        """The tick thread: events as they come, a tick every 1/tick_hz s."""
        period = 1.0 / self.config.tick_hz
        next_tick = time.monotonic()
        while not stop.is_set():
            wait = next_tick - time.monotonic()
            if wait > 0:
                try:
                    self._handle(self.events.get(timeout=wait))
                    continue
                except queue.Empty:
                    pass
            while True:  # drain whatever arrived before this tick
                try:
                    self._handle(self.events.get_nowait())
                except queue.Empty:
                    break
            self.tick()
            next_tick += period
            now = time.monotonic()
            if next_tick < now - period:  # fell behind (e.g. the machine was busy): resync
                next_tick = now

    # ---- Zenoh callbacks (decode, enqueue; the e-stop acts at once) -------------------

    def _on_pick(self, query: zenoh.Query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            self.events.put(("pick", query, rq.parse_pick(raw)))
        except BadRequest as exc:
            self._reject(query, rq.request_id_of(raw), "bad_request",
                         f"{exc.field}: {exc.message}", exc.field)

    def _on_cancel(self, query: zenoh.Query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            self.events.put(("cancel", query, rq.parse_cancel(raw)))
        except BadRequest as exc:
            self._reply(query, {"task": None, "state": "rejected", "error": "bad_request",
                                "message": f"{exc.field}: {exc.message}", "field": exc.field},
                        ok=False)

    def _on_estop(self, query: zenoh.Query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            engage = rq.parse_estop(raw)
        except BadRequest as exc:
            self._reply(query, {"error": "bad_request", "message": f"{exc.field}: "
                                f"{exc.message}", "field": exc.field,
                                "engaged": self.gate.engaged}, ok=False)
            return
        if engage:
            self.gate.engage()
            if self.io is not None:
                self.io.stop_all()  # before anything else: every motion stops now
        else:
            self.gate.release()
        self._reply(query, {"engaged": self.gate.engaged})
        self.events.put(("estop", engage))

    def _on_status(self, query: zenoh.Query) -> None:
        task = str(query.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            msg = self._status.get(task)
        if msg is None:
            row = self.journal.by_task(task)
            if row is not None:
                msg = self._status_msg(task, row["state"], row["stage"], row["progress"],
                                       row["message"], row["error"])
        if msg is None:
            query.reply_err(_dumps({"task": task, "error": "unknown_task",
                                    "message": f"no task {task!r}"}))
        else:
            query.reply(self.keys.status(task), _dumps(msg), encoding=JSON)

    def _on_tree(self, query: zenoh.Query) -> None:
        with self._lock:
            tree = dict(self._tree)
        query.reply(self.keys.tree, _dumps(tree), encoding=JSON)

    def _on_history(self, query: zenoh.Query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            req = decode_object(raw, max_bytes=rq.MAX_SMALL_BYTES)
            limit = int(number(req, "limit", 0, 500, default=50))
        except BadRequest as exc:
            self._reply(query, {"error": "bad_request", "field": exc.field,
                                "message": f"{exc.field}: {exc.message}"}, ok=False)
            return
        self._reply(query, {"tasks": self.journal.recent(limit)})

    def _on_map(self, query: zenoh.Query) -> None:
        """What the robot knows of its surroundings (map frame): the table, if configured."""
        self._reply(query, {"frame": "map", "table": self.config.table,
                            "workspace": {"min": list(self.config.workspace[0]),
                                          "max": list(self.config.workspace[1])}})

    # ---- the wrist camera for a UI (docs/ui.md) -----------------------------------------

    def camera_in_map(self) -> list[list[float]] | None:
        """The wrist camera's pose in map as the robot believes it: the EKF's base pose ·
        base_from_plate · FK(current joints) · tool_from_camera (hand-eye); None without
        the arm's joints."""
        st = self.io.arm_state() if self.io is not None else None
        joints = None if st is None else st.get("joints")
        if not joints or len(joints) < 5:
            return None
        sset = self.config.settings
        arm = map_from_arm(self._pose()[0], sset.base_from_plate, sset.arm_model)
        T = camera_pose(np.asarray(joints[:5], float), arm, sset.tool_from_camera,
                        sset.arm_model)
        return np.asarray(T).round(6).tolist()

    def _frame_meta(self, frame: Any) -> dict[str, Any]:
        i = frame.intrinsics
        table = self.config.table
        return {"stamp": frame.stamp, "width": i.width, "height": i.height, "fx": i.fx,
                "fy": i.fy, "cx": i.cx, "cy": i.cy, "frame": "map",
                "map_from_camera": self.camera_in_map(),
                "table_z": None if table is None else float(table["center"][2]),
                "task": self.active.task if self.active is not None else None}

    def _on_frame(self, frame: Any) -> None:
        """A stage's image (tick thread): `camera/image` with its believed pose, encoded
        and put off the tick thread."""
        meta = self._frame_meta(frame)
        threading.Thread(target=self._put_image, args=(frame.image, meta), daemon=True,
                         name="camera-image").start()

    def _put_image(self, image: np.ndarray, meta: dict[str, Any]) -> None:
        import cv2

        ok, png = cv2.imencode(".png", image)
        if ok:
            try:
                self._pubs["image"].put(png.tobytes(), attachment=_dumps(meta))
            except zenoh.ZError as exc:
                log.info("camera image not published: %s", exc)

    def _on_view(self, query: zenoh.Query) -> None:
        """`camera/view`: a fresh wrist image (PNG) with its intrinsics, believed
        `map_from_camera` and `table_z` in the attachment; answered from a thread."""
        if self.io is None or self.io.camera is None:
            self._reply(query, {"error": "camera_absent", "message": "this robot has no "
                                "camera"}, ok=False)
            return
        pending = self.io.camera.capture_async(5.0)

        def answer() -> None:
            import cv2

            from hardware.camera.client import CaptureError
            try:
                frame = pending.result(6.0)
                meta = self._frame_meta(frame)
                ok, png = cv2.imencode(".png", frame.image)
                if not ok:
                    raise CaptureError("the image could not be encoded")
                query.reply(query.key_expr, png.tobytes(), encoding=zenoh.Encoding.IMAGE_PNG,
                            attachment=_dumps(meta))
                query.drop()
            except CaptureError as exc:
                self._reply(query, {"error": "camera_failed", "message": str(exc)}, ok=False)
            except zenoh.ZError as exc:
                log.info("camera view not delivered: %s", exc)

        threading.Thread(target=answer, daemon=True, name="camera-view").start()

    def _reply(self, query: zenoh.Query, body: dict[str, Any], ok: bool = True) -> None:
        try:
            if ok:
                query.reply(query.key_expr, _dumps(body), encoding=JSON)
            else:
                query.reply_err(_dumps(body), encoding=JSON)
        except zenoh.ZError as exc:  # the asker went away
            log.info("reply not delivered: %s", exc)
        finally:
            query.drop()

    def _reject(self, query: zenoh.Query, rid: str | None, code: str, message: str,
                field_: str | None = None) -> None:
        body = {"id": rid, "state": "rejected", "error": code, "message": message}
        if field_ is not None:
            body["field"] = field_
        log.info("pick rejected: %s (%s)", message, code, extra={"request": rid, "error": code})
        self._reply(query, body, ok=False)

    # ---- tick thread ---------------------------------------------------------------------

    def _handle(self, event: tuple[Any, ...]) -> None:
        kind = event[0]
        if kind == "pick":
            self._pick(event[1], event[2])
        elif kind == "cancel":
            self._cancel(event[1], event[2])
        elif kind == "estop":
            log.log(logging.WARNING if event[1] else logging.INFO, "e-stop %s",
                    "engaged" if event[1] else "released",
                    extra={"task": self.active.task if self.active else None})
        elif kind == "alive":
            self._alive[event[1]] = bool(event[2])
            self._check_health()

    def _pick(self, query: zenoh.Query, req: rq.PickRequest) -> None:
        row = self.journal.by_request(req.id)
        if row is not None:
            self._reply(query, {"id": req.id, "task": row["task"], "state": "accepted",
                                "current": row["state"], "duplicate": True})
            return
        blocked = self.gate.blocked()
        if blocked:
            self._reject(query, req.id, *blocked)
            return
        if self.active is not None:
            self._reject(query, req.id, "busy", f"busy with task {self.active.task}")
            return
        why = self._outside(req.target, "object") or (
            None if req.place is None else self._outside(req.place, "place"))
        if why:
            self._reject(query, req.id, "out_of_workspace", why)
            return
        task = f"t-{uuid.uuid4().hex[:12]}"
        body = {"id": req.id, "object": {"position": req.target.tolist()},
                "place": None if req.place is None else {"position": req.place.tolist()},
                "model_points": None if req.model is None else len(req.model[0])}
        self.journal.create(task, req.id, body)
        assert self.io is not None
        root, ctx = build_pick_tree(self.io, self.config.settings)
        tree = py_trees.trees.BehaviourTree(root)
        inputs = Inputs(ctx)
        inputs.write(task=PickTask(task, req.id, req.target, req.place, req.model),
                     pose=self._pose()[0], estop=self.gate.engaged,
                     drivers_ok=not self.gate.down())
        self.active = Active(task, req.id, tree, inputs)
        self._reply(query, {"id": req.id, "task": task, "state": "accepted"})
        log.info("task accepted: target %s", req.target.round(3).tolist(),
                 extra={"task": task, "request": req.id})
        self._publish_status(force=True, transition=False)

    def _outside(self, p: np.ndarray, what: str) -> str | None:
        lo, hi = self.config.workspace
        if not all(lo[i] <= p[i] <= hi[i] for i in range(3)):
            return f"{what} position {p.round(3).tolist()} m is outside the workspace " \
                   f"{list(lo)}…{list(hi)} (map)"
        if not self.config.base:
            s = self.config.settings
            arm = map_from_arm(self._pose()[0], s.base_from_plate, s.arm_model)
            local = np.linalg.inv(arm) @ np.append(p, 1.0)
            r = float(np.hypot(local[0], local[1]))
            if r > self.config.arm_reach:
                return f"{what} position is {r:.2f} m from the arm's axis, beyond its reach " \
                       f"of {self.config.arm_reach:.2f} m (this robot has no base)"
        return None

    def _cancel(self, query: zenoh.Query, task: str) -> None:
        if self.active is not None and self.active.task == task:
            self.active.cancel = True
            self._finish("canceled", None, "canceled by request")
            self._reply(query, {"task": task, "state": "canceled"})
            return
        row = self.journal.by_task(task)
        if row is None:
            self._reply(query, {"task": task, "state": "unknown", "error": "unknown_task",
                                "message": f"no task {task!r}"}, ok=False)
        else:
            self._reply(query, {"task": task, "state": row["state"]})

    def _check_health(self) -> None:
        assert self.io is not None
        now = time.time()
        checks = {"arm": self._arm_health(now)}
        if self.io.base is not None:
            checks["base"] = self._base_health()
        for dev, (ok, why) in checks.items():
            if self.gate.set_health(dev, ok, why):
                log.warning("%s driver %s%s", dev, "back" if ok else "down: ", why,
                            extra={"task": self.active.task if self.active else None})
                if not ok:
                    self.io.stop_all()  # the other device stops too
            if ok and dev not in self._stopped_on_start:  # after a restart: leave it stopped
                self._stopped_on_start.add(dev)
                (self.io.arm_stop if dev == "arm" else self.io.base_stop)()

    def _arm_health(self, now: float) -> tuple[bool, str]:
        if not self._alive.get("arm"):
            return False, "the arm node is not running (no liveliness token)"
        st = self.io.arm_state() if self.io else None
        if st is None:
            return False, "no state from the arm node yet"
        age = now - float(st.get("stamp", 0.0))
        if age > self.config.stale:
            return False, f"the arm node's state is {age:.1f} s old (hung?)"
        if st.get("error"):
            return False, f"arm device error: {st['error']}"
        return True, ""

    def _base_health(self) -> tuple[bool, str]:
        if not self._alive.get("base"):
            return False, "the base node is not running (no liveliness token)"
        assert self.io is not None and self.io.base is not None
        odom, stamp = self.io.base.odom()
        if odom is None:
            return False, "no odometry from the base node yet"
        age = time.monotonic() - stamp
        if age > self.config.stale:
            return False, f"the base's odometry is {age:.1f} s old (hung?)"
        if odom.get("error"):
            return False, f"base device error: {odom['error']}"
        return True, ""

    def _pose(self) -> tuple[tuple[float, float, float], list[float]]:
        """The base's pose in map (EKF) and its covariance (row-major 3×3); the configured
        pose with zero covariance on a robot without a base."""
        if self.io is not None and self.io.base is not None:
            return self.io.base.pose()
        return tuple(self.config.base_pose), [0.0] * 9  # type: ignore[return-value]

    def tick(self) -> None:
        """One cycle of the tick thread: health, the tree, the publications."""
        now = time.monotonic()
        self.ticks.append(now)
        if self.io is not None and self.io.base is not None:
            self.io.base.pump()
        self._check_health()
        a = self.active
        if a is not None:
            try:
                a.tree.tick(pre_tick_handler=lambda _tree: self._pre_tick(a))
            except Exception as exc:  # noqa: BLE001 - a bug must not stop the tick thread
                log.exception("the tree raised", extra={"task": a.task})
                self._finish("aborted", "internal_error", f"{type(exc).__name__}: {exc}")
                self._publish_periodic(now)
                return
            if a.state == "accepted":
                a.state = "executing"
            self._publish_model(a)
            rep = a.inputs.read("report")
            if rep is not None:
                a.stage, a.progress, a.message = rep.stage, rep.progress, rep.message
            status = a.tree.root.status
            if status == Status.SUCCESS:
                self._finish("succeeded", None, "done")
            elif status == Status.FAILURE:
                self._finish("aborted", *self._why_failed(a))
            else:
                self._publish_status()
        self._publish_periodic(now)

    def _pre_tick(self, a: Active) -> None:
        """The blackboard inputs of this tick (tick thread): the base's pose in map, the
        latched e-stop, the drivers' health (the queue was drained just before)."""
        pose, cov = self._pose()
        a.inputs.write(pose=pose, pose_cov=cov, estop=self.gate.engaged,
                       drivers_ok=not self.gate.down())

    def _why_failed(self, a: Active) -> tuple[str, str]:
        if self.gate.engaged:
            return "estop", "the e-stop was engaged"
        down = self.gate.down()
        if down:
            dev, why = next(iter(down.items()))
            return "driver_down", f"the {dev} driver went down: {why}"
        failure = a.inputs.read("failure")
        if isinstance(failure, dict):
            return str(failure["code"]), f"{failure['stage']}: {failure['message']}"
        return "failed", "the pick tree failed"

    def _finish(self, state: str, error: str | None, message: str) -> None:
        a = self.active
        assert a is not None and self.io is not None
        if a.tree.root.status == Status.RUNNING:
            a.tree.interrupt()  # every running stage cancels its pending work
        if state != "succeeded":
            self.io.stop_all()
            crashed = (self.io.arm_state() or {}).get("crashed")
            if crashed and not self.gate.engaged:  # unblock (no motion) for the next task
                log.warning("arm motor(s) %s crashed: recovering them", crashed,
                            extra={"task": a.task})
                self.io.arm.send_async("recover", {})
        a.state, a.error = state, error
        a.message = message if state != "aborted" or not a.message else message
        if state == "succeeded":
            a.progress = 1.0
        self._publish_status(force=True)
        self._publish_tree(force=True)
        log.info("task %s%s: %s", state, f" ({error})" if error else "", message,
                 extra={"task": a.task, "state": state, "error": error, "stage": a.stage})
        a.inputs.clear()
        a.tree.shutdown()
        self.active = None

    # ---- publications --------------------------------------------------------------------

    def _status_msg(self, task: str, state: str, stage: str, progress: float, message: str,
                    error: str | None) -> dict[str, Any]:
        return {"task": task, "state": state, "stage": stage,
                "progress": round(float(progress), 4), "message": message, "error": error,
                "stamp": time.time()}

    def _cache_status(self, msg: dict[str, Any]) -> None:
        with self._lock:
            self._status[msg["task"]] = msg
            while len(self._status) > 200:
                self._status.pop(next(iter(self._status)))

    def _publish_status(self, force: bool = False, transition: bool = True) -> None:
        a = self.active
        assert a is not None
        msg = self._status_msg(a.task, a.state, a.stage, a.progress, a.message, a.error)
        with self._lock:
            before = self._status.get(a.task)
        changed = before is None or any(before[k] != msg[k] for k in
                                        ("state", "stage", "progress", "message", "error"))
        moved = before is None or before["state"] != msg["state"] or \
            before["stage"] != msg["stage"]
        now = time.monotonic()
        if not (force or changed or now - self._last["status"] >= STATUS_PERIOD):
            return
        self._cache_status(msg)
        self._last["status"] = now
        if changed or force:
            self.journal.update(a.task, a.state, a.stage, a.progress, a.message, a.error,
                                transition and (moved or a.state in FINAL))
        if moved:
            log.info("task %s stage %s", a.state, a.stage,
                     extra={"task": a.task, "stage": a.stage, "state": a.state})
        self.session.put(self.keys.status(a.task), _dumps(msg), encoding=JSON)
        self._publish_tree()

    def _publish_tree(self, force: bool = False) -> None:
        a = self.active
        if a is None:
            return
        sig = signature(a.tree.root)
        now = time.monotonic()
        if not force and (sig == a.tree_sig or now - self._last["tree"] < TREE_PERIOD):
            return
        a.tree_sig, self._last["tree"] = sig, now
        snap = snapshot(a.tree.root, a.task)
        with self._lock:
            self._tree = snap
        self._pubs["tree"].put(_dumps(snap))

    def _publish_model(self, a: Active) -> None:
        """`task/model/<task>` once the model exists and again when a grasp is chosen:
        up to 2000 of its points (map) and the grasp (pose, width) for a UI."""
        cloud, grasp = a.inputs.read("cloud"), a.inputs.read("grasp")
        if cloud is None or (a.model_sent[0] and a.model_sent[1] is grasp):
            return
        a.model_sent = (True, grasp)
        points = np.asarray(cloud[0])
        step = max(1, -(-len(points) // 2000))
        body = {"task": a.task, "points": points[::step].round(4).tolist(),
                "grasp": None if grasp is None else {"pose": grasp.pose.tolist(),
                                                     "width": grasp.width,
                                                     "F": grasp.score}}
        self.session.put(self.keys.model(a.task), _dumps(body), encoding=JSON)

    def mode(self) -> str:
        if self.gate.engaged:
            return "estop"
        if self.gate.down():
            return "fault"
        return "busy" if self.active is not None else "idle"

    def _robot_extras(self) -> dict[str, Any]:
        """What a UI shows besides the contract's fields: the battery (V, from the base
        node; None without one) and the arm (joints rad, moving)."""
        assert self.io is not None
        arm = self.io.arm_state() or {}
        base = self.io.base_state() or {}
        volts = base.get("battery")
        return {"battery": {"voltage": float(volts) if isinstance(volts, (int, float))
                            else None},
                "arm": {"joints": arm.get("joints"), "moving": arm.get("moving"),
                        "gripper": (arm.get("gripper") or {}).get("open_fraction")}}

    def tick_rate(self) -> float:
        """Ticks per second over the last ~2 s."""
        t = [x for x in self.ticks if x >= time.monotonic() - 2.0]
        return 0.0 if len(t) < 2 else (len(t) - 1) / (t[-1] - t[0])

    def _publish_periodic(self, now: float) -> None:
        state = (self.mode(), self.active.task if self.active else None,
                 tuple(sorted(self.gate.health().items())))
        if state != self._last_state or now - self._last["state"] >= STATE_PERIOD:
            self._last_state, self._last["state"] = state, now
            self._pubs["state"].put(_dumps({
                "mode": state[0], "task": state[1], "drivers": self.gate.health(),
                "estop": self.gate.engaged, "faults": self.gate.down(),
                "tick_hz": round(self.tick_rate(), 2), **self._robot_extras(),
                "stamp": time.time()}))
        if now - self._last["pose"] >= POSE_PERIOD:
            self._last["pose"] = now
            (x, y, th), cov = self._pose()
            self._pubs["pose"].put(_dumps({"x": x, "y": y, "theta": th, "covariance": cov,
                                           "stamp": time.time()}))
        if self.active is not None:
            self._publish_tree()
