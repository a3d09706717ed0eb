"""`python -m app bench [--json] [--repeats N]`: the executive's numbers, measured on the
real daemon, the real arm node and the Katana emulator at real speed (time scale 1).

- e-stop latency: from sending the estop query to the first arm state sample after
  which the encoders no longer change (the node publishes at 50 Hz: ±20 ms resolution),
  with the arm in the middle of the approach move; the base is included when present.
- tick rate while planning: the daemon's ticks during the plan stage (the planner runs
  in a worker process), and the longest gap between ticks.
- task-interface round trip: a status query (answered in the callback), a pick answered
  by the tick thread (rejected as out of the workspace), an estop release (no-op).
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from .harness import TARGET, RobotUnderTest, wait_until


def _ms(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    return {"median_ms": round(1e3 * statistics.median(v), 1),
            "max_ms": round(1e3 * v[-1], 1), "min_ms": round(1e3 * v[0], 1), "n": len(v)}


class ArmSamples:
    """(receive time, encoders) of every arm state sample, from the daemon's session."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.samples: list[tuple[float, tuple[int, ...]]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(f"robot/{robot}/arm/state", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.samples.append((time.monotonic(), tuple(msg["encoders"])))

    def after(self, t0: float) -> list[tuple[float, tuple[int, ...]]]:
        with self._lock:
            return [s for s in self.samples if s[0] >= t0]

    def close(self) -> None:
        self._sub.undeclare()


def _moving(arm: ArmSamples) -> bool:
    s = arm.after(time.monotonic() - 0.1)
    return len(s) >= 2 and s[-1][1] != s[-2][1]


def estop_latency(robot: RobotUnderTest, repeats: int) -> dict[str, Any]:
    arm = ArmSamples(robot.daemon.daemon.session, robot.name)
    latencies = []
    try:
        for i in range(repeats):
            ok, reply = robot.pick(f"bench-estop-{i}-{time.time()}")
            task = reply["task"]
            robot.wait_stage(task, "approach", 120.0)
            wait_until(lambda: _moving(arm), 30.0, "arm moving")
            t0 = time.monotonic()
            robot.client.estop(True)

            def still(t0: float = t0) -> float | None:
                s = arm.after(t0)
                for a, b in zip(s, s[1:], strict=False):
                    if a[1] == b[1]:
                        return a[0]
                return None

            t_still = wait_until(still, 10.0, "arm still after the e-stop")
            latencies.append(t_still - t0)
            robot.wait_final(task, 10.0)
            robot.client.estop(False)
            robot.wait_mode("idle")
    finally:
        arm.close()
    out = _ms(latencies)
    out["base"] = "no base driver in this set-up" if not robot.config.base else "included"
    return out


class BaseSamples:
    """(receive time, v, w) of every base odometry message, from the daemon's session."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.samples: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(f"robot/{robot}/base/odom", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        msg = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.samples.append((time.monotonic(), float(msg.get("v", 0.0)),
                                 float(msg.get("w", 0.0))))

    def after(self, t0: float) -> list[tuple[float, float, float]]:
        with self._lock:
            return [s for s in self.samples if s[0] >= t0]

    def close(self) -> None:
        self._sub.undeclare()


def estop_latency_base(robot: RobotUnderTest, repeats: int) -> dict[str, Any]:
    """E-stop while the base drives to the stance: until its odometry reports it still
    (|v| < 5 mm/s, |w| < 0.01 rad/s; odometry at the SIP rate, 10 Hz) and the arm too."""
    base = BaseSamples(robot.daemon.daemon.session, robot.name)
    arm = ArmSamples(robot.daemon.daemon.session, robot.name)
    total, base_only, physical = [], [], []
    try:
        for i in range(repeats):
            ok, reply = robot.pick(f"bench-base-{i}-{time.time()}")
            task = reply["task"]
            wait_until(lambda task=task: (s := base.after(time.monotonic() - 0.3)) and
                       abs(s[-1][1]) > 0.05, 60.0, "base driving")
            true_stop: list[float] = []
            watcher = threading.Thread(target=_watch_true_stop, args=(
                robot.base.model, true_stop), daemon=True)
            t0 = time.monotonic()
            watcher.start()
            robot.client.estop(True)

            def still(t0: float = t0) -> float | None:
                b = next((s[0] for s in base.after(t0) if abs(s[1]) < 0.005
                          and abs(s[2]) < 0.01), None)
                a = arm.after(t0)
                a_t = next((x[0] for x, y in zip(a, a[1:], strict=False) if x[1] == y[1]),
                           None)
                return None if b is None or a_t is None else (max(a_t, b) - t0, b - t0)

            both = wait_until(still, 10.0, "base and arm still after the e-stop")
            total.append(both[0])
            base_only.append(both[1])
            watcher.join(5.0)
            if true_stop:
                physical.append(true_stop[0] - t0)
            robot.wait_final(task, 10.0)
            robot.client.estop(False)
            robot.wait_mode("idle")
    finally:
        base.close()
        arm.close()
    client = robot.daemon.daemon.io.base.client
    acks = []
    for _ in range(5):
        t = time.perf_counter()
        client.send("estop", {}, 5.0)
        acks.append(time.perf_counter() - t)
    return {"all_still": _ms(total), "base_still": _ms(base_only),
            "base_true_stop": _ms(physical) if physical else None,
            "base_estop_command_ack": _ms(acks)}


def _watch_true_stop(model: Any, out: list[float], timeout: float = 3.0) -> None:
    """The moment the base emulator's true velocity reaches zero (polled at ~1 kHz)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v, w = model.velocity()
        if abs(v) < 1e-3 and abs(w) < 1e-3:
            out.append(time.monotonic())
            return
        time.sleep(0.001)


def tick_rate_while_planning(robot: RobotUnderTest, repeats: int) -> dict[str, Any]:
    daemon = robot.daemon.daemon
    rates, gaps = [], []
    for i in range(repeats):
        ok, reply = robot.pick(f"bench-plan-{i}-{time.time()}")
        task = reply["task"]
        robot.wait_stage(task, "plan", 60.0)
        start = time.monotonic()
        wait_until(lambda task=task: robot.status(task)["stage"] != "plan", 120.0, "plan done",
                   period=0.01)
        end = time.monotonic()
        ticks = [t for t in daemon.ticks if start <= t <= end]
        if len(ticks) >= 3:
            rates.append((len(ticks) - 1) / (ticks[-1] - ticks[0]))
            gaps.append(max(b - a for a, b in zip(ticks, ticks[1:], strict=False)))
        robot.client.cancel(task)
        robot.wait_mode("idle")
    return {"configured_hz": robot.config.tick_hz,
            "median_hz": round(statistics.median(rates), 2) if rates else None,
            "min_hz": round(min(rates), 2) if rates else None,
            "longest_gap_ms": round(1e3 * max(gaps), 1) if gaps else None, "runs": len(rates)}


def round_trips(robot: RobotUnderTest, repeats: int) -> dict[str, Any]:
    c = robot.client
    ok, reply = robot.pick(f"bench-rt-{time.time()}")
    task = reply["task"]
    c.cancel(task)
    robot.wait_mode("idle")
    results: dict[str, list[float]] = {"status": [], "pick_rejected": [], "estop_release": []}
    for i in range(max(repeats * 10, 20)):
        for name, call in (("status", lambda: c.status(task)),
                           ("pick_rejected", lambda i=i: c.pick((5.0, 0, 0.1), rid=f"far{i}")),
                           ("estop_release", lambda: c.estop(False))):
            t = time.perf_counter()
            call()
            results[name].append(time.perf_counter() - t)
    return {k: _ms(v) for k, v in results.items()}


def main(args: Any) -> int:
    repeats = max(1, int(args.repeats))
    print("starting the daemon, the Katana emulator and the arm node ...", file=sys.stderr)
    robot = RobotUnderTest(Path(tempfile.mkdtemp(prefix="app-bench-")), time_scale=1.0)
    try:
        out = {
            "estop_latency": estop_latency(robot, repeats),
            "tick_rate_while_planning": tick_rate_while_planning(robot, repeats),
            "round_trip": round_trips(robot, repeats),
            "target": list(TARGET),
        }
    finally:
        robot.close()
    print("starting the daemon with the arm and the base ...", file=sys.stderr)
    mobile = RobotUnderTest(Path(tempfile.mkdtemp(prefix="app-bench-")), time_scale=1.0,
                            base=True, base_in_process=True, standoff=0.9)
    try:
        out["estop_latency_with_base"] = estop_latency_base(mobile, repeats)
    finally:
        mobile.close()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        e, t, r = out["estop_latency"], out["tick_rate_while_planning"], out["round_trip"]
        print(f"e-stop latency (request -> arm still): median {e['median_ms']} ms, "
              f"max {e['max_ms']} ms over {e['n']} ({e['base']})")
        print(f"tick rate while planning: median {t['median_hz']} Hz, min {t['min_hz']} Hz "
              f"(configured {t['configured_hz']} Hz), longest gap {t['longest_gap_ms']} ms")
        for k, v in r.items():
            print(f"round trip {k}: median {v['median_ms']} ms, max {v['max_ms']} ms")
        b = out["estop_latency_with_base"]
        print(f"e-stop latency while the base drives (request -> base and arm still): median "
              f"{b['all_still']['median_ms']} ms, max {b['all_still']['max_ms']} ms "
              f"(base alone: median {b['base_still']['median_ms']} ms; odometry at 10 Hz; the "
              f"base node acknowledges its estop command in "
              f"{b['base_estop_command_ack']['median_ms']} ms)")
        if b["base_true_stop"]:
            print(f"  the base's true velocity (emulator) is zero after: median "
                  f"{b['base_true_stop']['median_ms']} ms, max {b['base_true_stop']['max_ms']} ms")
    return 0
