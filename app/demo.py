"""`python -m app demo --sim`: the whole pick in the simulated world, as a person runs it.

Starts the simulated robot (`python -m app run --sim`, its own process: the world, the
emulators, the real driver nodes and the daemon), asks the world where the object stands,
sends the pick with a place target over Zenoh as the tablet does, follows the task's
status (one progress line on stderr), and writes into `--out DIR`:
- `grasp.png`, `place.png`: the world (close to the object) when the gripper has closed
  and when the object is set down (`end.png` instead when the task never reached the
  place); `overview.png`: the world at the end;
- `model.png`: the model the robot built with the grasp it chose (task/model/<task>);
- `report.json`: object, seed, the task's end, the object's distance from the place
  target, the wall and simulated seconds of every stage (docs/sim.md "The full pick").
Exit 0 only when the task succeeded with the object within `--tolerance` (2 cm) of the
place target, 1 otherwise, 2 on bad arguments. Physics decides what is held: the
report's placement error is the world's true object pose.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

STAGES = ("receive", "drive", "orbit", "model", "plan", "correct", "approach", "grasp",
          "lift", "carry", "place", "home")
PLACE_SHIFT = 0.12  # m along the table edge from the object to the default place target
DEMO_OBJECT = "cube-40"
"""The object the demo picks when none is named: the one the simulated-pick benchmark
placed most often (docs/app.md "What runs today"); any other is `--object NAME`."""
START_TIMEOUT = 120.0  # s of wall time for the simulated robot to come up
STALE = 3.0  # s without a driver state before the daemon calls it hung (default 1 s): on
# a loaded machine the simulated arm's 50 Hz node falls a second behind now and then


@dataclass
class StageTime:
    """Time spent in one stage (summed over re-tries): wall and simulated seconds."""

    wall: float = 0.0
    sim: float = 0.0
    entered: int = 0


@dataclass
class PickReport:
    """What one simulated pick did (SI units, map frame)."""

    object: str
    seed: int
    time_scale: float
    target: list[float]
    place: list[float]
    state: str = "not_started"
    error: str | None = None
    message: str = ""
    placement_error: float | None = None  # m, horizontal, object vs place target (true)
    placed: bool = False
    wall_time: float = 0.0  # s, command → end
    sim_time: float = 0.0  # s of simulated time, command → end
    stages: dict[str, StageTime] = field(default_factory=dict)
    pictures: dict[str, str] = field(default_factory=dict)
    crashes: int = 0
    last_crash: Any = None  # the contacts of the world's last crash or bump (sim/world)
    grasp: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["stages"] = {k: {"wall": round(v.wall, 3), "sim": round(v.sim, 3),
                             "entered": v.entered} for k, v in self.stages.items()}
        return out


class DemoError(RuntimeError):
    """The simulated robot did not come up or did not answer."""


class SimulatedRobot:
    """`python -m app run --sim …` as a child process, with a client session on its
    endpoint. `close()` stops it (SIGTERM, then SIGKILL)."""

    def __init__(self, robot: str, obj: str | None, seed: int, time_scale: float,
                 log_path: Path | None = None, extra: Sequence[str] = ()) -> None:
        import zenoh

        from hardware.nodekit.zenoh_config import SessionOptions, build_config

        cmd = [sys.executable, "-m", "app", "run", "--sim", "--robot", robot, "--seed",
               str(seed), "--time-scale", f"{time_scale:g}", *extra]
        if obj:
            cmd += ["--object", obj]
        self.robot = robot
        self._log = open(log_path, "w") if log_path else subprocess.DEVNULL  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._log, text=True,
                                     start_new_session=True)
        self.endpoint = self._first_line(START_TIMEOUT)
        self.session = zenoh.open(build_config(SessionOptions(connect=(self.endpoint,))))

    def _first_line(self, timeout: float) -> str:
        got: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: got.put(self.proc.stdout.readline()),  # type: ignore[union-attr]
                         daemon=True).start()
        try:
            line = got.get(timeout=timeout).strip()
        except queue.Empty:
            self.close()
            raise DemoError(f"the simulated robot printed no endpoint within {timeout:g} s"
                            ) from None
        if not line.startswith("tcp/"):
            code = self.proc.wait(timeout=10)
            raise DemoError(f"the simulated robot did not start (exit {code}); see its log")
        return line

    def query(self, key: str, body: dict[str, Any] | None = None, timeout: float = 10.0
              ) -> tuple[bytes, dict[str, Any]]:
        """(payload, attachment JSON or {}) of the first ok reply; DemoError otherwise."""
        for reply in self.session.get(f"robot/{self.robot}/{key}",
                                      payload=json.dumps(body or {}), timeout=timeout):
            if reply.ok is None:
                raise DemoError(f"{key}: {reply.err.payload.to_bytes()[:200]!r}")
            att = reply.ok.attachment
            return reply.ok.payload.to_bytes(), (json.loads(att.to_bytes()) if att else {})
        raise DemoError(f"no answer on {key} within {timeout:g} s")

    def world(self) -> dict[str, Any]:
        return json.loads(self.query("sim/world")[0])

    def picture(self, path: Path, focus: str = "object") -> str | None:
        try:
            png, _ = self.query("sim/picture", {"focus": focus}, timeout=20.0)
        except DemoError:
            return None
        path.write_bytes(png)
        return str(path)

    def close(self) -> None:
        if getattr(self, "session", None) is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            self.session = None
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(timeout=20)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(timeout=10)
        if self._log is not subprocess.DEVNULL:
            self._log.close()


def targets(world: dict[str, Any], shift: float = PLACE_SHIFT
            ) -> tuple[list[float], list[float]]:
    """The pick target (the object's footprint centre, 3 cm up) and a place target on the
    table `shift` m along the edge that faces the base, towards the table's middle."""
    obj = world["objects"][0]["position"]
    cx, cy, _ = world["table"]["center"]
    sx, sy = world["table"]["size"]
    bx, by = world["base"]["x"], world["base"]["y"]
    z = float(obj[2]) + 0.03
    # the edge facing the base: along y when the base is off the table's x side
    if abs(bx - cx) / sx >= abs(by - cy) / sy:
        dy = shift if obj[1] < cy else -shift
        place = [float(obj[0]), float(obj[1]) + dy, z]
    else:
        dx = shift if obj[0] < cx else -shift
        place = [float(obj[0]) + dx, float(obj[1]), z]
    return [float(obj[0]), float(obj[1]), z], place


def _progress_line(msg: dict[str, Any], t0: float) -> str:
    p = float(msg.get("progress") or 0.0)
    bar = "#" * int(round(p * 10))
    return (f"[{time.monotonic() - t0:6.1f} s] {msg.get('state', '?'):9s} "
            f"{msg.get('stage') or '-':9s} [{bar:10s}] {str(msg.get('message', ''))[:90]}")


def model_picture(model: dict[str, Any], path: Path, table_z: float | None) -> str | None:
    """The robot's model (points in map) with the chosen grasp's hand (grasp.render)."""
    import numpy as np

    from grasp.render import render_grasp

    pts = np.asarray(model.get("points") or [], float).reshape(-1, 3)
    if not len(pts):
        return None

    class _Cloud:
        points = pts

        def __len__(self) -> int:
            return len(pts)

    g = model.get("grasp") or {}
    pose = np.asarray(g["pose"], float) if g.get("pose") is not None else None
    render_grasp(_Cloud(), None, pose, g.get("width"), path, table=table_z,
                 title=f"model ({len(pts)} points) and the chosen grasp "
                       f"(F = {g.get('F', float('nan')):.2f})" if pose is not None
                 else f"model ({len(pts)} points), no grasp chosen")
    return str(path)


def run_pick(obj: str | None, seed: int = 0, time_scale: float = 5.0,
             out: Path | None = None, tolerance: float = 0.02, timeout: float = 900.0,
             place_shift: float = PLACE_SHIFT, robot: str = "demo",
             on_line: Callable[[str], None] | None = None,
             extra: Sequence[str] = ()) -> PickReport:
    """One pick in a freshly started simulated robot; pictures and report into `out`."""
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if "--config" not in extra:  # a loaded 2-core machine runs world, drivers and daemon
        cfg = Path(tempfile.mkdtemp(prefix="pick-demo-")) / "robot.toml"
        cfg.write_text(f"[daemon]\nstale = {STALE:g}\n")
        extra = (*extra, "--config", str(cfg))
    sim = SimulatedRobot(robot, obj, seed, time_scale,
                         out / "daemon.log" if out is not None else None, extra)
    try:
        return _pick(sim, obj, seed, time_scale, out, tolerance, timeout, place_shift,
                     on_line or (lambda s: None))
    finally:
        sim.close()


def _pick(sim: SimulatedRobot, obj: str | None, seed: int, time_scale: float,
          out: Path | None, tolerance: float, timeout: float, place_shift: float,
          say: Callable[[str], None]) -> PickReport:
    import zenoh

    from .client import TaskClient

    client = TaskClient(sim.session, sim.robot)
    deadline = time.monotonic() + START_TIMEOUT
    while True:  # the daemon answers before its driver nodes are up
        try:
            state = client.state(timeout=3.0)
            if state.get("mode") == "idle" and all((state.get("drivers") or {}).values()):
                break
        except Exception:  # noqa: BLE001 - not publishing yet
            state = {}
        if time.monotonic() > deadline or sim.proc.poll() is not None:
            raise DemoError(f"the simulated robot is not ready (state {state})")
    world = sim.world()
    target, place = targets(world, place_shift)
    name = world["objects"][0]["name"]
    report = PickReport(name, seed, time_scale, target, place)
    events: queue.Queue[tuple[str, dict[str, Any]]] = queue.Queue()
    models: dict[str, Any] = {}

    def on_status(sample: zenoh.Sample) -> None:
        events.put(("status", json.loads(sample.payload.to_bytes())))

    def on_model(sample: zenoh.Sample) -> None:
        models["latest"] = json.loads(sample.payload.to_bytes())

    subs = [sim.session.declare_subscriber(f"robot/{sim.robot}/task/status/*", on_status),
            sim.session.declare_subscriber(f"robot/{sim.robot}/task/model/*", on_model)]
    try:
        ok, reply = client.pick(target, place, timeout=10.0)
        if not ok:
            report.state, report.error = "rejected", reply.get("error")
            report.message = str(reply.get("message", ""))
            return report
        task = reply["task"]
        t0, sim0 = time.monotonic(), float(world.get("sim_time", 0.0))
        stage, since, sim_since = None, t0, sim0
        last_poll = t0
        final: dict[str, Any] | None = None
        while final is None:
            if time.monotonic() - t0 > timeout:
                client.cancel(task)
                report.state, report.error = "timeout", "timeout"
                report.message = f"no end within {timeout:g} s of wall time (cancelled)"
                break
            try:
                kind, msg = events.get(timeout=1.0)
            except queue.Empty:
                if time.monotonic() - last_poll < 3.0:
                    continue
                last_poll = time.monotonic()
                try:
                    ok, msg = client.status(task, timeout=3.0)
                except Exception:  # noqa: BLE001 - the next poll may answer
                    continue
                if not ok:
                    continue
            if msg.get("task") != task:
                continue
            say(_progress_line(msg, t0))
            new = msg.get("stage")
            if new != stage or msg.get("state") in ("succeeded", "aborted", "canceled"):
                now_w = time.monotonic()
                try:
                    now_s = float(sim.world().get("sim_time", 0.0))
                except DemoError:
                    now_s = sim_since
                if stage is not None:
                    st = report.stages.setdefault(stage, StageTime())
                    st.wall += now_w - since
                    st.sim += now_s - sim_since
                if new is not None and new != stage:
                    report.stages.setdefault(new, StageTime()).entered += 1
                    if out is not None and new == "lift":  # the gripper has just closed
                        shot = sim.picture(out / "grasp.png")
                        if shot:
                            report.pictures["grasp"] = shot
                    if out is not None and new == "home" and stage == "place":
                        shot = sim.picture(out / "place.png")
                        if shot:
                            report.pictures["place"] = shot
                stage, since, sim_since = new, now_w, now_s
            if msg.get("state") in ("succeeded", "aborted", "canceled"):
                final = msg
        end = sim.world()
        report.wall_time = time.monotonic() - t0
        report.sim_time = float(end.get("sim_time", 0.0)) - sim0
        if final is not None:
            report.state, report.error = final["state"], final.get("error")
            report.message = str(final.get("message", ""))
        pos = end["objects"][0]["position"]
        report.placement_error = math.hypot(pos[0] - place[0], pos[1] - place[1])
        held = bool(end["objects"][0].get("held"))
        report.placed = (report.state == "succeeded" and not held
                         and report.placement_error <= tolerance)
        report.crashes = int(end.get("physics", {}).get("crashes", 0))
        report.last_crash = end.get("physics", {}).get("last_crash")
        model = models.get("latest")
        if model is not None:
            report.grasp = model.get("grasp")
        if out is not None:
            if "place" not in report.pictures:  # the object where the task left it
                name = "place" if "place" in report.stages else "end"
                shot = sim.picture(out / f"{name}.png")
                if shot:
                    report.pictures[name] = shot
            shot = sim.picture(out / "overview.png", focus="overview")
            if shot:
                report.pictures["overview"] = shot
            if model is not None:
                pic = model_picture(model, out / "model.png", float(end["table"]["center"][2]))
                if pic:
                    report.pictures["model"] = pic
            (out / "report.json").write_text(json.dumps(report.to_json(), indent=2) + "\n")
        return report
    finally:
        for s in subs:
            s.undeclare()


def main(argv: Sequence[str] | None = None) -> int:
    from common.cli import OneLineParser

    ap = OneLineParser(prog="python -m app demo",
                       description="pick an object in the simulated world and place it")
    ap.add_argument("--sim", action="store_true", required=True,
                    help="the simulated robot (the only one this demo drives)")
    ap.add_argument("--object", default=DEMO_OBJECT,
                    help=f"the object on the table (sim_stubs.world.OBJECT_NAMES; default "
                    f"{DEMO_OBJECT})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-scale", type=float, default=5.0,
                    help="simulated seconds per wall second (default 5)")
    ap.add_argument("--out", default="demo-out", help="directory for pictures and report")
    ap.add_argument("--tolerance", type=float, default=0.02, help="m, placed within")
    ap.add_argument("--timeout", type=float, default=900.0, help="s of wall time")
    ap.add_argument("--config", help="robot.toml whose [pick] settings the daemon takes")
    args = ap.parse_args(argv)
    if not 0 < args.time_scale <= 100:
        ap.error("--time-scale: must be in (0, 100]")
    if args.object is not None:
        from sim_stubs.world import OBJECT_NAMES

        if args.object not in OBJECT_NAMES:
            ap.error(f"--object: {args.object!r} is not one of {', '.join(OBJECT_NAMES)}")
    out = Path(args.out)
    try:
        rep = run_pick(args.object, args.seed, args.time_scale, out, args.tolerance,
                       args.timeout, on_line=lambda s: print(s, file=sys.stderr, flush=True),
                       extra=("--config", str(Path(args.config).resolve())) if args.config
                       else ())
    except DemoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    err = "n/a" if rep.placement_error is None else f"{rep.placement_error * 1000:.1f} mm"
    print(f"{rep.object}: {rep.state}{' (' + rep.error + ')' if rep.error else ''}, "
          f"placed {err} from the target, {rep.wall_time:.0f} s wall / {rep.sim_time:.0f} s "
          f"simulated", file=sys.stderr)
    print(f"report {out / 'report.json'}")
    for k, v in rep.pictures.items():
        print(f"{k} {v}")
    return 0 if rep.placed else 1


if __name__ == "__main__":
    sys.exit(main())
