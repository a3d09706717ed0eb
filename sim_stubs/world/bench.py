"""``python -m sim_stubs.world.bench [--json] [--seconds S]``: how fast the world runs.

Prints the world's build time, physics steps per second of wall time (arm sweeping, hand
open; and holding nothing vs. squeezing), the wrist camera's render time per frame (with
its PNG encoding), a 800×600 picture's, and the coupled loop at a time scale: the share of
simulated time the physics had to skip because the machine was too slow (0 = keeps up).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence

import numpy as np


def _median_ms(fn, count: int) -> float:  # noqa: ANN001 - a thunk
    times = []
    for _ in range(count):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000.0 * float(np.median(times))


def measure(seconds: float = 2.0, time_scale: float = 10.0) -> dict[str, float]:
    """The numbers of the module docstring (s, steps/s, ms, fractions)."""
    from .config import WorldConfig
    from .coupling import Coupling, CouplingThread
    from .emulators import make_katana
    from .physics import World
    from .render import WorldRenderer, encode_png

    start = time.perf_counter()
    world = World(WorldConfig())
    build = time.perf_counter() - start
    steps = round(seconds / world.model.opt.timestep)
    q0, q1 = np.array([0.0, 1.2, -1.0, 0.3, 0.0]), np.array([0.8, 0.9, -1.4, 0.6, 1.0])
    world.teleport(q0, (0.0, 0.0, 0.0))
    start = time.perf_counter()
    world.advance(seconds, q1, (0.0, 0.0, 0.0), 0.025)
    step_rate = steps / (time.perf_counter() - start)
    renderer = WorldRenderer(world)
    try:
        renderer.sync()
        wrist = _median_ms(lambda: encode_png(renderer.wrist_image()), 15)
        picture = _median_ms(lambda: renderer.overview((800, 600)), 5)
    finally:
        renderer.close()

    firmware = make_katana(time_scale, calibrated=True)
    coupled = World(WorldConfig(texture_size=256))
    coupling = Coupling(coupled, firmware)
    thread = CouplingThread(coupling)
    from sim_stubs.katana.probe import ask, set_motor

    from .arm import GRIPPER_CLOSED_ENCODER, encoders_from_joints

    try:
        start_sim = firmware.now()
        # the arm sweeps while the world follows: targets sent on the emulator's own wire
        # requests (no driver: sim_stubs share no code with hardware/)
        for sid, target in enumerate(encoders_from_joints(q1), start=1):
            ask(firmware, set_motor(sid, 24, int(round(target))))
        ask(firmware, set_motor(6, 24, GRIPPER_CLOSED_ENCODER))
        time.sleep(seconds)
        simulated = firmware.now() - start_sim
    finally:
        thread.close()
        firmware.close()
    return {"build_s": build, "physics_steps_per_s": step_rate,
            "physics_realtime_factor": step_rate * world.model.opt.timestep,
            "wrist_frame_png_ms": wrist, "picture_800x600_ms": picture,
            "coupled_time_scale": time_scale,
            "coupled_skipped_fraction": coupling.stats.skipped / max(simulated, 1e-9),
            "coupled_syncs_per_s": coupling.stats.syncs / seconds}


def main(argv: Sequence[str] | None = None) -> int:
    from common.cli import OneLineParser

    parser = OneLineParser(prog="python -m sim_stubs.world.bench", description=__doc__)
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated s per run")
    parser.add_argument("--time-scale", type=float, default=10.0,
                        help="time scale of the coupled run")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= 60):
        parser.error("--seconds must be in (0, 60]")
    if not (math.isfinite(args.time_scale) and 0 < args.time_scale <= 100):
        parser.error("--time-scale must be in (0, 100]")
    numbers = measure(args.seconds, args.time_scale)
    if args.json:
        print(json.dumps(numbers))
    else:
        for key, value in numbers.items():
            print(f"{key:28s} {value:12.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
