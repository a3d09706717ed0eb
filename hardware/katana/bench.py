"""Speed targets of the Katana stack (numbers, not tests):

    python -m hardware.katana.bench [--json] [--only NAME ...] [--reads N] [--poses N]
        [--seconds S] [--moves N] [--stops N] [--read-timeout S]

- `refusal`: a move refused with the firmware error frame: driver time to the named
  refusal, and the command line's whole run until exit 1 (target ≤ 1 s).
- `safety`: on a line where the emulator corrupts 0 %, 10 % or 30 % of its replies (and
  30 % with 5 % lost): the fraction of moves that reach their target, and the stop
  latency (from the `stop()` call until every motor is confirmed still by reading back),
  median / p95 / max, with KNI's 0.3 s reply timeout (a lost reply costs that much).

- `encoder_read`: reading all encoders through the driver and an emulator process on a
  pty: median round trip (target ≤ 5 ms).
- `ik`: vectorised inverse kinematics of random reachable poses (target ≥ 200,000
  poses/s), and forward kinematics for comparison.
- `node_state`: the Zenoh node's state rate seen by a subscriber on loopback, idle and
  while it serves a long move (target ≥ 10 Hz); `node_state_45ms_reads` the same with
  the emulator answering encoder reads after 45 ms, like the real arm.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from . import kinematics
from .arm import Katana
from .model import default_model

ROOT = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def emulator_process(*flags: str, calibrated: bool = True) -> Iterator[str]:
    """`python -m sim_stubs.katana --pty [--calibrated] FLAGS` as its own process (its
    command line, docs/interfaces.md); yields the pty path."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cal = ["--calibrated"] if calibrated else []
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_stubs.katana", "--pty", *cal, *flags],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        path = proc.stdout.readline().strip()  # type: ignore[union-attr]
        if not path:
            raise RuntimeError(f"the emulator printed no pty path (flags {flags})")
        yield path
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def bench_encoder_read(reads: int) -> dict[str, Any]:
    with emulator_process() as path, Katana.open(path) as arm:
        for _ in range(20):
            arm.read_encoders()
        times = np.empty(reads)
        for i in range(reads):
            t0 = time.perf_counter()
            arm.read_encoders()
            times[i] = time.perf_counter() - t0
    ms = times * 1e3
    return {
        "reads": reads,
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "target_median_ms": 5.0,
        "met": bool(np.median(ms) <= 5.0),
    }


# (corrupt rate, lost rate, emulated encoder-read latency s)
SAFETY_LINES = (
    (0.0, 0.0, 0.0),
    (0.1, 0.0, 0.0),
    (0.3, 0.0, 0.0),
    (0.3, 0.05, 0.0),
    (0.3, 0.05, 0.045),
)
SAFETY_POSES = ([0.5, 1.0, 0.3, -0.2, 0.4], [0.0, 0.5, 0.0, 0.0, 0.0])
STOP_FROM = [2.5, 1.0, 0.0, 0.0, 0.0]


def _safety_line(
    corrupt: float,
    lost: float,
    latency: float,
    moves: int,
    stops: int,
    read_timeout: float,
    seed: int,
) -> dict[str, Any]:
    import logging

    from .errors import KatanaError

    logging.getLogger("hardware.katana").setLevel(logging.ERROR)  # retries are expected
    flags = ["--corrupt-rate", str(corrupt), "--drop-rate", str(lost), "--seed", str(seed)]
    flags += ["--read-latency", str(latency)]
    ok_moves, latencies, stop_failures = 0, [], 0
    with emulator_process(*flags, "--time-scale", "10") as path:
        with Katana.open(path, timeout=read_timeout) as arm:
            for i in range(moves):
                try:
                    arm.move_joints(SAFETY_POSES[i % 2])
                    ok_moves += 1
                except KatanaError as e:
                    print(f"bench: move failed: {e}", file=sys.stderr)
            for i in range(stops):
                try:  # a move to stop (its failures count as move failures)
                    moves += 1
                    arm.move_joints(SAFETY_POSES[0])
                    arm.move_joints(STOP_FROM, wait=False)
                    ok_moves += 1
                except KatanaError as e:
                    print(f"bench: move before stop {i} failed: {e}", file=sys.stderr)
                time.sleep(0.05)  # underway (10× clock: 0.5 s of motion)
                try:
                    latencies.append(arm.stop().latency)
                except KatanaError as e:
                    stop_failures += 1
                    print(f"bench: stop {i} failed: {e}", file=sys.stderr)
            stats = arm.transport.stats
    lat = np.array(latencies) * 1e3 if latencies else np.array([np.nan])
    return {
        "corrupt_rate": corrupt,
        "lost_rate": lost,
        "read_latency_s": latency,
        "moves": moves,
        "move_success_rate": ok_moves / max(moves, 1),
        "stops": stops,
        "stops_confirmed": len(latencies),
        "stop_failures": stop_failures,
        "stop_latency_median_ms": float(np.median(lat)),
        "stop_latency_p95_ms": float(np.percentile(lat, 95)),
        "stop_latency_max_ms": float(np.max(lat)),
        "link_retries": stats.retries,
        "link_failures": stats.failures,
    }


def bench_safety(moves: int, stops: int, read_timeout: float) -> dict[str, Any]:
    """Move success rate and stop latency on lines with corrupted and lost replies."""
    lines = {}
    for corrupt, lost, latency in SAFETY_LINES:
        name = f"corrupt_{round(corrupt * 100)}pct"
        name += f"_lost_{round(lost * 100)}pct" if lost else ""
        name += f"_reads_{round(latency * 1000)}ms" if latency else ""
        print(f"bench: safety {name} …", file=sys.stderr, flush=True)
        lines[name] = _safety_line(corrupt, lost, latency, moves, stops, read_timeout, seed=7)
    worst = lines[list(lines)[-1]]
    return {
        "read_timeout_s": read_timeout,
        "lines": lines,
        "target_move_success_rate": 1.0,
        "met": bool(
            all(r["move_success_rate"] == 1.0 and r["stop_failures"] == 0 for r in lines.values())
        ),
        "worst_stop_latency_p95_ms": worst["stop_latency_p95_ms"],
    }


def bench_refusal(n: int) -> dict[str, Any]:
    """A move the arm refuses with the firmware's error frame (not calibrated): the time
    until the driver raises the named refusal, and the whole command line's run (Python
    start-up included) until it exits 1 (target ≤ 1 s)."""
    from .errors import NotCalibrated

    times = []
    with emulator_process("--refuse-style", "error", calibrated=False) as path:
        with Katana.open(path) as arm:
            for _ in range(n):
                t0 = time.perf_counter()
                try:
                    arm.move_joints([0.0, 1.0, 0.0, 0.0, 0.0])
                except NotCalibrated:
                    times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "hardware.katana",
                "--port",
                path,
                "move",
                "0",
                "1",
                "0",
                "0",
                "0",
            ],
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
            capture_output=True,
            text=True,
            timeout=60,
        )
        cli = time.perf_counter() - t0
    ms = np.array(times) * 1e3 if times else np.array([np.nan])
    return {
        "refusals": len(times),
        "of": n,
        "driver_median_ms": float(np.median(ms)),
        "driver_max_ms": float(np.max(ms)),
        "cli_exit_code": out.returncode,
        "cli_stderr_lines": len(out.stderr.strip().splitlines()),
        "cli_s": cli,
        "target_s": 1.0,
        "met": bool(len(times) == n and out.returncode == 1 and cli <= 1.0),
    }


def bench_ik(n: int) -> dict[str, Any]:
    model = default_model()
    rng = np.random.default_rng(0)
    q = rng.uniform(model.lower, model.upper, size=(n, 5))
    poses = kinematics.forward_batch(q)
    best_ik = best_fk = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        sol, ok = kinematics.inverse_batch(poses)
        best_ik = min(best_ik, time.perf_counter() - t0)
        t0 = time.perf_counter()
        kinematics.forward_batch(q)
        best_fk = min(best_fk, time.perf_counter() - t0)
    err = np.linalg.norm(kinematics.forward_batch(sol[ok])[:, :3, 3] - poses[ok][:, :3, 3], axis=1)
    return {
        "poses": n,
        "solved_fraction": float(ok.mean()),
        "max_position_error_m": float(err.max()),
        "ik_poses_per_s": n / best_ik,
        "fk_poses_per_s": n / best_fk,
        "target_ik_poses_per_s": 200_000,
        "met": bool(n / best_ik >= 200_000),
    }


def bench_node_state(seconds: float, read_latency: float = 0.0) -> dict[str, Any]:
    """State messages per second seen by a subscriber, idle and while the node serves a
    long move command; `read_latency` (s) delays the emulator's `N` replies like the
    real arm's 40–55 ms encoder reads."""
    import zenoh

    from hardware.nodekit.zenoh_config import loopback_config

    from .client import KatanaClient
    from .keys import ArmKeys
    from .node import ArmNode, NodeConfig

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    stamps: list[float] = []
    flag_ages: list[float] = []

    def on_state(sample: zenoh.Sample) -> None:
        stamps.append(time.monotonic())
        age = json.loads(sample.payload.to_bytes()).get("flags_age")
        if age is not None:
            flag_ages.append(age)

    flags = ("--read-latency", str(read_latency))
    with emulator_process(*flags) as path, Katana.open(path) as arm:
        a = zenoh.open(loopback_config(listen=[endpoint]))
        b = zenoh.open(loopback_config(connect=[endpoint]))
        node = ArmNode(arm, a, NodeConfig("bench", rate=20.0, heartbeat_timeout=0))
        node.start()
        client = KatanaClient(b, "bench", heartbeat=False)
        sub = b.declare_subscriber(ArmKeys("bench").state, on_state)
        time.sleep(seconds)
        idle = len(stamps) / seconds
        stamps.clear()
        pending = client.send_async("move", {"joints": [2.5, 1.0, 0.0, 0.0, 0.0]})
        time.sleep(seconds)
        moving = len(stamps) / seconds
        moved = not pending.done()  # still moving at the end of the measurement
        gaps = np.diff(stamps) if len(stamps) > 1 else np.array([np.nan])
        client.stop()
        sub.undeclare()
        client.close()
        node.close()
        b.close()
        a.close()
    return {
        "read_latency_s": read_latency,
        "configured_hz": 20.0,
        "idle_hz": idle,
        "moving_hz": moving,
        "move_still_running": moved,
        "max_gap_moving_s": float(np.nanmax(gaps)),
        "max_flags_age_s": float(max(flag_ages, default=float("nan"))),
        "target_hz": 10.0,
        "met": bool(min(idle, moving) >= 10.0),
    }


def bench_node_state_real_latency(seconds: float) -> dict[str, Any]:
    return bench_node_state(seconds, read_latency=0.045)


def main(argv: list[str] | None = None) -> int:
    from common.cli import OneLineParser, bounded_float

    ap = OneLineParser(prog="python -m hardware.katana.bench", description=__doc__)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--only",
        action="append",
        choices=("encoder_read", "ik", "node_state", "node_state_45ms_reads", "safety", "refusal"),
        help="run only these benchmarks (repeatable)",
    )
    ap.add_argument("--reads", type=int, default=500)
    ap.add_argument("--poses", type=int, default=100_000)
    ap.add_argument(
        "--seconds", type=bounded_float(0, 60), default=2.0, help="per node-state measurement"
    )
    ap.add_argument("--moves", type=int, default=40, help="moves per line quality (safety)")
    ap.add_argument("--stops", type=int, default=20, help="stops per line quality (safety)")
    ap.add_argument(
        "--read-timeout",
        type=bounded_float(0, 5),
        default=0.3,
        help="driver reply timeout in the safety benchmark (s, KNI: 0.3)",
    )
    args = ap.parse_args(argv)
    benches = {
        "encoder_read": lambda: bench_encoder_read(args.reads),
        "ik": lambda: bench_ik(args.poses),
        "node_state": lambda: bench_node_state(args.seconds),
        "node_state_45ms_reads": lambda: bench_node_state_real_latency(args.seconds),
        "safety": lambda: bench_safety(args.moves, args.stops, args.read_timeout),
        "refusal": lambda: bench_refusal(20),
    }
    results = {}
    for name, fn in benches.items():
        if args.only and name not in args.only:
            continue
        print(f"bench: {name} …", file=sys.stderr, flush=True)
        results[name] = fn()
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for name, r in results.items():
            print(f"{name}: " + ", ".join(_fmt(k, v) for k, v in r.items()))
    return 0


def _fmt(key: str, value: Any) -> str:
    if isinstance(value, float):
        return f"{key}={value:.4g}"
    if isinstance(value, dict):
        return f"{key}={{" + ", ".join(_fmt(k, v) for k, v in value.items()) + "}"
    return f"{key}={value}"


if __name__ == "__main__":
    sys.exit(main())
