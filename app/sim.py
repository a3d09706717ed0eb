"""`app run --sim`: the whole simulated robot on one machine (docs/app.md "Simulation").

With the simulated world (`sim_stubs.world.launch`) installed, one call builds it: the
MuJoCo world with its camera, the Katana and base emulators it drives, served on ports
the real drivers open. Without it, the Katana emulator (and the base emulator when the
base driver exists) run alone as child processes: no camera, so the orbit/model stages
fail with `camera_absent` unless a task brings its own model — and `--sim` says so.
The real driver nodes always run as child processes (so a test can kill one).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import subprocess
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import procs

log = logging.getLogger("app.sim")
KATANA_RATE = 50.0  # Hz state rate of the simulated arm's node: a finer e-stop measurement


def _have(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


@dataclass
class SimRobot:
    """What --sim started: driver ports, whether there is a camera and a base, the arm's
    mounting plate in base_link (x, y, z, yaw) and the camera in the tool frame."""

    katana_port: str
    base_port: str | None
    camera: bool
    arm_mount: tuple[float, float, float, float]
    tool_from_camera: np.ndarray | None
    notes: list[str] = field(default_factory=list)
    children: list[subprocess.Popen[str]] = field(default_factory=list)
    world: Any = None
    base_start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    table: dict[str, list[float]] | None = None
    nodes: dict[str, subprocess.Popen[str]] = field(default_factory=dict)

    def close(self) -> None:
        for proc in reversed(list(self.nodes.values()) + self.children):
            procs.stop(proc)
        if self.world is not None:
            self.world.close()


def launch(robot: str, endpoint: str, obj: str | None = None, seed: int = 0,
           time_scale: float = 1.0, session: Any = None,
           base_start: tuple[float, float, float] | None = None) -> SimRobot:
    """Start the simulated robot; the driver nodes connect to the daemon at `endpoint`;
    the world (when installed) serves its camera and sim/world keys on `session`."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering on the CPU
    world_launch = None
    if _have("sim_stubs.world"):
        import sim_stubs.world as world_pkg

        world_launch = getattr(world_pkg, "launch", None)
    if world_launch is not None:
        try:
            sim = _with_world(world_launch, robot, obj, seed, time_scale, session, base_start)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - the world's own failure, named in one line
            raise procs.ChildError(f"the simulated world did not start: "
                                   f"{type(exc).__name__}: {exc}") from None
    else:
        sim = _emulators_only(time_scale)
    try:
        _start_nodes(sim, robot, endpoint)
    except procs.ChildError:
        sim.close()
        raise
    return sim


def _with_world(world_launch: Any, robot: str, obj: str | None, seed: int,
                time_scale: float, session: Any,
                base_start: tuple[float, float, float] | None) -> SimRobot:
    """The world helper's one call (sim_stubs.world.launch(SimConfig(...)))."""
    from dataclasses import replace

    from sim_stubs.world import SimConfig
    from sim_stubs.world.config import ARM_MOUNT, WorldConfig

    world_cfg = WorldConfig() if base_start is None else replace(WorldConfig(),
                                                                 base_start=base_start)
    world = world_launch(SimConfig(object=obj or "box", seed=seed, robot=robot,
                                   session=session, time_scale=time_scale,
                                   katana_calibrated=True, world=world_cfg))
    notes = ["simulated world running: table, object, wrist camera, physics"]
    base_port = getattr(world, "base_port", None)
    if not _have("hardware.base.node"):
        notes.append("base driver node (hardware.base.node) not available: arm only, the "
                     "base stands where the world put it")
        base_port = None
    wcfg = world.config.world
    return SimRobot(str(world.katana_port), base_port, True, (*ARM_MOUNT, 0.0),
                    np.asarray(wcfg.tool_from_camera, float), notes, world=world,
                    base_start=tuple(float(v) for v in wcfg.base_start),
                    table={"center": [float(v) for v in wcfg.table.center],
                           "size": [float(v) for v in wcfg.table.size]})


def _emulators_only(time_scale: float) -> SimRobot:
    notes = ["simulated world (sim_stubs.world.launch) not available: no camera — the "
             "orbit/model stages fail with camera_absent unless a task brings its model"]
    katana, port = katana_emulator(time_scale)
    children = [katana]
    base_port = None
    if _have("hardware.base.node") and _have("sim_stubs.base"):
        base = procs.spawn("sim_stubs.base", ["--pty", "--time-scale", str(time_scale)])
        base_port = procs.first_line(base, "base emulator")
        children.append(base)
    else:
        notes.append("base driver node (hardware.base.node) not available: arm only")
    mount = (0.10, 0.0, 0.237, 0.0)
    return SimRobot(port, base_port, False, mount, None, notes, children)


def arm_node(port: str, robot: str, endpoint: str, rate: float = KATANA_RATE
             ) -> subprocess.Popen[str]:
    """The real Katana driver node on `port`, connecting to `endpoint`."""
    return procs.spawn("hardware.katana.node", [
        "--port", port, "--robot", robot, "--connect", endpoint, "--no-multicast",
        "--rate", str(rate)])


def katana_emulator(time_scale: float = 1.0, faults: tuple[str, ...] = ()
                    ) -> tuple[subprocess.Popen[str], str]:
    """The Katana emulator (calibrated) on a pty: (process, pty path)."""
    proc = procs.spawn("sim_stubs.katana", ["--pty", "--calibrated", "--time-scale",
                                            str(time_scale), *faults])
    return proc, procs.first_line(proc, "Katana emulator")


def _start_nodes(sim: SimRobot, robot: str, endpoint: str) -> None:
    sim.nodes["arm"] = arm_node(sim.katana_port, robot, endpoint)
    if sim.base_port is not None:
        sim.nodes["base"] = procs.spawn("hardware.base.node", [
            "--port", sim.base_port, "--robot", robot, "--connect", endpoint])
