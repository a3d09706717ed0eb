"""Start the whole simulated robot in-process: ``launch(SimConfig(...)) -> SimRobot``
(docs/sim.md, "Launching").

It builds the world, starts the Katana and base emulators and serves them where the real
drivers can open them (``SimRobot.katana_port``, ``SimRobot.base_port``: a pty path or a
``socket://127.0.0.1:PORT`` URL), runs the physics thread that couples them to the world,
and serves the camera and true-state keys on Zenoh (an existing session, or a new one
listening on ``SimConfig.listen``).
"""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from numpy.typing import ArrayLike

from .config import WorldConfig
from .coupling import Coupling, CouplingThread
from .emulators import BaseLike, KatanaLike, make_base, make_katana
from .objects import OBJECT_NAMES
from .physics import Collision, World
from .render import RenderThread, encode_png, object_viewpoint, overview_viewpoint
from .serve import WorldServer, check_robot_name


@dataclass(frozen=True)
class SimConfig:
    """How to start the simulated robot.

    ``object``: the object on the table (:data:`OBJECT_NAMES`); ``seed``: its placement
    and textures, and the base's odometry drift; ``robot``: the NAME in the keys;
    ``session``: a Zenoh session to serve on (None: open one listening on ``listen``, e.g.
    ``tcp/127.0.0.1:7448``; None: a free loopback port); ``time_scale``: emulated seconds
    per wall second for both emulators and the physics; ``ports``: "pty" or "tcp" for the
    emulators; ``katana_calibrated``: start the arm as if calibrated; ``world``: the rest of
    the world (table, base start, hand, camera), its object and seed replaced by the above;
    ``base_drift``: the base emulator's odometry drift (``sim_stubs.base.DriftModel``; None:
    its default); ``throttle``: slow the emulators' clocks down (to no less than 1×) when
    the machine cannot step the physics as fast as they run, instead of coarser physics;
    ``katana_faults`` / ``base_faults``: the emulators' own fault injections
    (``sim_stubs.katana.Faults``, ``sim_stubs.base.Faults``; None: none).
    """

    object: str = "box"
    seed: int = 0
    robot: str = "sim"
    session: zenoh.Session | None = None
    listen: str | None = None
    time_scale: float = 1.0
    ports: str = "pty"
    katana_calibrated: bool = False
    world: WorldConfig = field(default_factory=WorldConfig)
    base_drift: Any = None
    throttle: bool = True
    katana_faults: Any = None
    base_faults: Any = None

    def check(self) -> None:
        """ValueError naming the first bad field."""
        if self.object not in OBJECT_NAMES:
            raise ValueError(f"unknown object '{self.object}' (known: {', '.join(OBJECT_NAMES)})")
        check_robot_name(self.robot)
        if not (isinstance(self.time_scale, int | float) and math.isfinite(self.time_scale)
                and 0 < self.time_scale <= 100):
            raise ValueError(f"time scale must be in (0, 100], got {self.time_scale!r}")
        if self.ports not in ("pty", "tcp"):
            raise ValueError(f"ports must be 'pty' or 'tcp', got {self.ports!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")


def _collisions_json(collisions: Sequence[Collision]) -> list[dict[str, Any]]:
    return [{"robot": c.robot_geom, "other": c.other_geom, "depth": c.depth,
             "motor": None if c.motor is None else c.motor + 1, "driven": c.driven}
            for c in collisions]


def free_loopback_endpoint() -> str:
    """A tcp/127.0.0.1:PORT endpoint on a port that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _session(listen: str) -> zenoh.Session:
    """The world's own peer session: listening on `listen` only, multicast scouting off
    (loopback by default, docs/sim.md)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


class SimRobot:
    """The running simulated robot. Attributes: ``katana_port``, ``base_port`` (what the
    drivers open), ``endpoint`` (the Zenoh endpoint it listens on, None with a given
    session), ``robot`` (NAME), ``world``, ``katana``, ``base``, ``coupling``."""

    def __init__(self, config: SimConfig, world: World, katana: KatanaLike, base: BaseLike,
                 session: zenoh.Session, own_session: bool, endpoint: str | None) -> None:
        self.config = config
        self.robot = config.robot
        self.world, self.katana, self.base = world, katana, base
        self.endpoint = endpoint
        self._session, self._own_session = session, own_session
        self._closed = False
        self._server: WorldServer | None = None
        self._physics: CouplingThread | None = None
        self._renders: RenderThread | None = None
        try:
            self.katana_port = self._serve(katana)
            self.base_port = self._serve(base)
            self.coupling = Coupling(world, katana, base)
            self.coupling.sync()  # the world stands where the emulators are from the start
            self._renders = RenderThread(world)
            self._physics = CouplingThread(self.coupling, throttle=config.throttle)
            self._server = WorldServer(session, config.robot, self._renders, self.true_state,
                                       self.inject)
        except BaseException:
            self.close()
            raise

    def _serve(self, emulator: Any) -> str:
        if self.config.ports == "tcp":
            return f"socket://127.0.0.1:{emulator.serve_tcp(0)}"
        return str(emulator.serve_pty())

    def true_state(self) -> dict[str, Any]:
        """The ``sim/world`` payload now (true values, map frame)."""
        with self.world.lock:
            state = self.world.true_state(time.time())
        stats = self.coupling.stats
        state["physics"] = {"crashes": stats.crashes, "gripper_blocks": stats.blocks,
                            "base_bumps": stats.bumps, "skipped": stats.skipped,
                            "time_scale": self.time_scale, "error": self._physics_error(),
                            "last_collisions": _collisions_json(stats.last_collisions),
                            "last_crash": _collisions_json(stats.last_crash)}
        return state

    def picture(self, path: str | Path | None = None, eye: ArrayLike | None = None,
                target: ArrayLike | None = None, size: tuple[int, int] = (800, 600),
                focus: str = "overview") -> bytes:
        """PNG of the world now from ``eye`` looking at ``target`` (map, m); by default from
        the fixed overview viewpoint (``focus="overview"``) or close to the object
        (``focus="object"``: the grasp, the place); written to ``path`` when given."""
        if focus not in ("overview", "object"):
            raise ValueError(f"focus must be 'overview' or 'object', got {focus!r}")

        def shoot(r: Any) -> bytes:
            r.sync()
            with self.world.lock:
                view = overview_viewpoint(r.world) if focus == "overview" else (
                    object_viewpoint(r.world))
            e = view[0] if eye is None else np.asarray(eye, float)
            t = view[1] if target is None else np.asarray(target, float)
            return encode_png(r.picture(e, t, size))

        if self._renders is None or self._closed:
            raise RuntimeError("the simulated robot is closed")
        png = self._renders.call(shoot)
        if path is not None:
            Path(path).write_bytes(png)
        return png

    def inject(self, request: dict[str, Any]) -> dict[str, Any]:
        """One fault of the fault tests (the ``sim/fault`` key, docs/sim.md): ``{"stall":
        bool}`` stalls the base's wheels (or frees them); ``{"crash_motor": k}`` crashes
        the Katana's motor k (1…6) as a collision does; ``{"squeeze": N}`` sets each
        finger's force limit; ``{"slip": [dx, dy, dθ], "over": s}`` makes the base's wheels
        slip: its true pose moves by (dx, dy) m in map and dθ rad, spread over ``over`` s
        of wall time (default 1), while its encoders count nothing of it (odometry drift).
        Raises BadRequest naming the field."""
        import threading

        from common.payload import BadRequest, number, numbers

        keys = set(request) - {"over"}
        if len(keys) != 1:
            raise BadRequest("fault", "give exactly one of stall, crash_motor, squeeze, slip")
        key = keys.pop()
        if key == "stall":
            if not isinstance(request["stall"], bool):
                raise BadRequest("stall", "must be true or false")
            self.base.stall(request["stall"])
            return {"stall": request["stall"]}
        if key == "crash_motor":
            v = number(request, "crash_motor", 0, 6)
            if v != int(v):  # type: ignore[arg-type]
                raise BadRequest("crash_motor", "must be a motor number 1…6")
            k = int(v)  # type: ignore[arg-type]
            self.katana.crash_motor(k - 1)
            return {"crash_motor": k}
        if key == "squeeze":
            n = float(number(request, "squeeze", 1e-3, 100.0))  # type: ignore[arg-type]
            self.set_squeeze(n)
            return {"squeeze": n}
        if key == "slip":
            d = numbers(request, "slip", (3,))
            if float(np.hypot(d[0], d[1])) > 0.5 or abs(float(d[2])) > 0.5:
                raise BadRequest("slip", "at most 0.5 m and 0.5 rad")
            over = float(number(request, "over", 0.0, 60.0, default=1.0))  # type: ignore[arg-type]
            steps = max(1, int(over / 0.02))

            def slide() -> None:
                for _ in range(steps):
                    if self._closed:
                        return
                    x, y, th = self.base.true_pose()
                    self.base.set_true_pose(x + d[0] / steps, y + d[1] / steps,
                                            th + d[2] / steps)
                    time.sleep(over / steps)

            threading.Thread(target=slide, daemon=True, name="sim-slip").start()
            return {"slip": [float(v) for v in d], "over": over}
        raise BadRequest(key, "unknown fault (stall, crash_motor, squeeze, slip)")

    def set_squeeze(self, newtons: float) -> None:
        """Change each finger's force limit now (N, > 0): e.g. weaken the grip so that a
        held object slips (fault tests)."""
        with self.world.lock:
            self.world.set_squeeze(newtons)

    def _physics_error(self) -> str | None:
        error = None if self._physics is None else self._physics.error
        return None if error is None else str(error)

    @property
    def time_scale(self) -> float:
        """The emulators' time scale now (the requested one unless throttled)."""
        return self._physics.time_scale if self._physics is not None else self.config.time_scale

    def placement_error(self, target: ArrayLike) -> float:
        """Horizontal distance (m) from the object's true position to ``target`` (x, y[, z]
        in map): how far from the place target the object stands."""
        with self.world.lock:
            pos, _ = self.world.object_pose()
        goal = np.asarray(target, float)
        return float(np.hypot(*(pos[:2] - goal[:2])))

    def close(self) -> None:
        """Stop everything that :func:`launch` started (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for part in (self._server, self._physics, self._renders, self.katana, self.base):
            if part is not None:
                part.close()
        if self._own_session:
            self._session.close()

    def __enter__(self) -> SimRobot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def launch(config: SimConfig = SimConfig()) -> SimRobot:
    """Start the simulated robot of ``config``; ValueError names a bad field."""
    config.check()
    world_config = replace(config.world, obj=config.object, seed=config.seed)
    world = World(world_config)
    katana = make_katana(config.time_scale, config.katana_calibrated, config.katana_faults)
    base = make_base(config.time_scale, config.seed, world_config.base_start, config.base_drift,
                     config.base_faults)
    endpoint, own = None, config.session is None
    try:
        if own:
            endpoint = config.listen or free_loopback_endpoint()
            session = _session(endpoint)
        else:
            session = config.session  # type: ignore[assignment]
    except BaseException:
        katana.close()
        base.close()
        raise
    return SimRobot(config, world, katana, base, session, own, endpoint)
