"""`python -m app.ui.bench [--json] [--repeats N] [--time-scale S]`: the tablet page's
numbers, measured in Debian's headless Chromium against the real simulated robot
(`python -m app run --sim --ui`, a subprocess) on loopback (docs/ui.md "Measured").

- page load: from `page.goto` to the `load` event, and to the first live state on screen
  (`connection` = connected), a fresh browser context each time (nothing cached);
- state on screen: for every `state` sample, the daemon's `stamp` to the page's DOM update
  (the page records wall time − stamp; same machine, same clock), idle and during a pick;
- e-stop: from the tap on the page's E-STOP (the page's own pointerdown time) to every
  motion stopped: the arm's encoders unchanged between two consecutive arm-node samples
  (50 Hz, ±20 ms) and, if the base was moving at the tap, its odometry still (|v| < 5 mm/s,
  |w| < 0.01 rad/s; 10 Hz), with the arm moving in the orbit of a pick.
Targets (issue 14): state ≤ 200 ms, e-stop ≤ 150 ms, page load ≤ 1 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _stats(values: list[float]) -> dict[str, float]:
    v = sorted(values)
    if not v:
        return {"n": 0}
    return {"median_ms": round(statistics.median(v), 1),
            "p95_ms": round(v[min(len(v) - 1, int(0.95 * len(v)))], 1),
            "max_ms": round(v[-1], 1), "min_ms": round(v[0], 1), "n": len(v)}


def measure(repeats: int, time_scale: float) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    from app.harness import wait_until

    from .live import (
        Samples,
        SimDaemon,
        arm_moving,
        arm_still_at,
        base_moving_at,
        base_still_at,
        chromium,
    )

    robot = SimDaemon(Path(tempfile.mkdtemp(prefix="ui-bench-")), time_scale=time_scale)
    out: dict[str, Any] = {"time_scale": time_scale}
    try:
        wait_until(lambda: robot.query("sim/world"), 60.0, "the simulated world")
        with sync_playwright() as pw:
            browser = chromium(pw)
            loads, live = [], []
            for _ in range(repeats):
                ctx = browser.new_context(viewport={"width": 1280, "height": 800})
                page = ctx.new_page()
                t0 = time.perf_counter()
                page.goto(robot.url, wait_until="load")
                loads.append(1e3 * (time.perf_counter() - t0))
                page.get_by_test_id("connection").filter(has_text="connected").wait_for(
                    timeout=10_000)
                live.append(1e3 * (time.perf_counter() - t0))
                ctx.close()
            out["page_load"] = _stats(loads)
            out["page_live"] = _stats(live)

            ctx = browser.new_context(viewport={"width": 1280, "height": 800}, has_touch=True)
            page = ctx.new_page()
            page.goto(robot.url)
            page.get_by_test_id("connection").filter(has_text="connected").wait_for()
            page.evaluate("window.uiProbe.stateLatencyMs.length = 0")
            time.sleep(6.0)
            out["state_idle"] = _stats(page.evaluate("window.uiProbe.stateLatencyMs"))

            arm = Samples(robot.session, robot.key("arm/state"))
            odom = Samples(robot.session, robot.key("base/odom"))
            obj = robot.world()["objects"][0]["position"]
            stops, arm_only, busy, base_moving = [], [], [], 0
            try:
                for i in range(repeats):
                    ok = robot.query("task/pick", {"id": f"ui-bench-{i}-{time.time()}",
                                                   "object": {"position": obj},
                                                   "place": None})
                    if not ok or ok.get("state") != "accepted":
                        raise RuntimeError(f"the pick was not accepted: {ok}")
                    page.evaluate("window.uiProbe.stateLatencyMs.length = 0")
                    wait_until(lambda: arm_moving(arm), 120.0, "the arm moving", period=0.01)
                    busy += page.evaluate("window.uiProbe.stateLatencyMs")
                    page.get_by_test_id("estop").tap()
                    tap = page.evaluate("window.uiProbe.estopTapAt") / 1e3
                    t_arm = wait_until(lambda t=tap: arm_still_at(arm, t), 5.0, "the arm still")
                    t_base = wait_until(lambda t=tap: base_still_at(odom, t), 5.0,
                                      "the base still")
                    stops.append(1e3 * (max(t_arm, t_base) - tap))
                    base_moving += base_moving_at(odom, tap)
                    arm_only.append(1e3 * (t_arm - tap))
                    page.get_by_test_id("mode").filter(has_text="estop").wait_for()
                    wait_until(lambda: robot.state().get("task") is None, 15.0, "the task ended")
                    page.get_by_test_id("release").click()
                    page.get_by_test_id("mode").filter(has_text="idle").wait_for()
            finally:
                arm.close()
                odom.close()
            out["state_during_pick"] = _stats(busy)
            out["estop_all_still"] = _stats(stops)
            out["estop_arm_still"] = _stats(arm_only)
            out["estop_base_was_moving"] = base_moving  # of the e-stops
            ctx.close()
            browser.close()
    finally:
        robot.close()
    return out


def _table(r: dict[str, Any]) -> str:
    rows = [("page load (goto → load event)", "page_load", 1000),
            ("page live (goto → connected)", "page_live", None),
            ("state on screen, idle", "state_idle", 200),
            ("state on screen, during a pick", "state_during_pick", 200),
            ("e-stop tap → arm and base still", "estop_all_still", 150),
            ("e-stop tap → arm still", "estop_arm_still", None)]
    lines = [f"time scale {r['time_scale']:g}; base moving at {r.get('estop_base_was_moving', 0)}"
             " of the e-stops", f"{'':34s} {'median':>8s} {'p95':>8s} "
             f"{'max':>8s} {'n':>4s}  target"]
    for label, key, target in rows:
        s = r.get(key, {})
        if not s.get("n"):
            lines.append(f"{label:34s} (no samples)")
            continue
        lines.append(f"{label:34s} {s['median_ms']:8.1f} {s['p95_ms']:8.1f} {s['max_ms']:8.1f} "
                     f"{s['n']:4d}  {'' if target is None else f'≤ {target} ms'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.ui.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=3, help="page loads and e-stops (1–20)")
    ap.add_argument("--time-scale", type=float, default=1.0,
                    help="the emulators' clock speed-up (1: real time)")
    args = ap.parse_args(argv)
    if not 1 <= args.repeats <= 20:
        ap.error("--repeats must be 1–20")
    if not 0.1 <= args.time_scale <= 20:
        ap.error("--time-scale must be 0.1–20")
    from .live import LiveError

    try:
        r = measure(args.repeats, args.time_scale)
    except (LiveError, RuntimeError, TimeoutError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(r) if args.json else _table(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
