"""Images of the world: the wrist camera and pictures from a fixed viewpoint, headless.

MuJoCo renders on the CPU through EGL (``MUJOCO_GL`` defaults to ``egl``; ``osmesa``
works too). One :class:`WorldRenderer` owns the OpenGL context and its own copy of the
world's state, so rendering never blocks the physics for longer than copying the state;
use it from one thread (:class:`RenderThread` serialises requests from many threads).
Images are RGB uint8 H×W×3.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import queue  # noqa: E402
import threading  # noqa: E402
from collections.abc import Callable  # noqa: E402
from concurrent.futures import Future  # noqa: E402
from typing import TypeVar  # noqa: E402

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from perception.geometry import look_at  # noqa: E402

from .physics import World  # noqa: E402

_OPENCV_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])
T = TypeVar("T")


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """PNG bytes of an RGB image."""
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


class WorldRenderer:
    """Renders a :class:`World`'s current state. Call :meth:`close` when done."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._data = mujoco.MjData(world.model)
        k = world.config.intrinsics
        self._wrist = mujoco.Renderer(world.model, k.height, k.width)
        self._pictures: dict[tuple[int, int], mujoco.Renderer] = {}
        self._view = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_CAMERA, "view")
        self.time = 0.0

    def sync(self) -> float:
        """Copy the world's state (under its lock); returns its simulated time (s)."""
        w = self.world
        with w.lock:
            self._data.qpos[:] = w.data.qpos
            self._data.ctrl[:] = w.data.ctrl
            self.time = w.time
        mujoco.mj_kinematics(w.model, self._data)
        mujoco.mj_camlight(w.model, self._data)
        return self.time

    def wrist_image(self) -> NDArray[np.uint8]:
        """What the wrist camera sees at the last :meth:`sync` (intrinsics' size)."""
        self._wrist.update_scene(self._data, camera="wrist")
        return self._wrist.render().copy()

    def wrist_depth(self) -> NDArray[np.float32]:
        """Depth (m along the optical axis, H×W; ``inf`` where nothing is seen) of the
        wrist camera at the last :meth:`sync`."""
        self._wrist.update_scene(self._data, camera="wrist")
        self._wrist.enable_depth_rendering()
        try:
            depth = self._wrist.render().astype(np.float32)
        finally:
            self._wrist.disable_depth_rendering()
        far = self.world.model.vis.map.zfar * self.world.model.stat.extent
        depth[depth >= 0.99 * far] = np.inf
        return depth

    def picture(self, eye: ArrayLike, target: ArrayLike, size: tuple[int, int] = (800, 600),
                fovy_deg: float = 45.0) -> NDArray[np.uint8]:
        """The world at the last :meth:`sync` seen from ``eye`` looking at ``target`` (map,
        m), ``size`` = (width, height) px, vertical field of view in degrees."""
        width, height = size
        renderer = self._pictures.get(size)
        if renderer is None:
            renderer = mujoco.Renderer(self.world.model, height, width)
            self._pictures[size] = renderer
        pose = look_at(np.asarray(eye, float), np.asarray(target, float))[0]
        model = self.world.model
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, (pose[:3, :3] @ _OPENCV_TO_MUJOCO).ravel())
        model.cam_pos[self._view], model.cam_quat[self._view] = pose[:3, 3], quat
        model.cam_fovy[self._view] = fovy_deg
        mujoco.mj_kinematics(model, self._data)
        mujoco.mj_camlight(model, self._data)
        renderer.update_scene(self._data, camera="view")
        return renderer.render().copy()

    def overview(self, size: tuple[int, int] = (800, 600)) -> NDArray[np.uint8]:
        """The world from a fixed viewpoint: behind and beside the robot's start, looking
        at the table edge nearest the robot."""
        eye, target = overview_viewpoint(self.world)
        return self.picture(eye, target, size)

    def close(self) -> None:
        """Release the OpenGL contexts (idempotent)."""
        for r in [self._wrist, *self._pictures.values()]:
            r.close()
        self._pictures.clear()


def overview_viewpoint(world: World) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A fixed eye and target (map, m) that show the table, the object and the robot
    standing before the table."""
    cx, cy, h = world.config.table.center
    bx, by, _ = world.config.base_start
    target = np.array([(cx * 2 + bx) / 3, (cy * 2 + by) / 3, h * 0.9])
    side = np.array([-(cy - by), cx - bx])
    side = side / max(np.linalg.norm(side), 1e-9)
    back = np.array([cx - bx, cy - by]) / max(np.hypot(cx - bx, cy - by), 1e-9)
    eye_xy = target[:2] + 1.6 * side - 0.6 * back
    return np.array([eye_xy[0], eye_xy[1], h + 1.0]), target


def object_viewpoint(world: World, distance: float = 0.7
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An eye ``distance`` m from the object, 35° above it, from the side of the robot's
    base (turned 60° off the base → object line so the hand does not hide it), looking at
    the object: for pictures of the grasp and the place (map, m)."""
    position, _ = world.object_pose()
    bx, by, _ = world.base_pose()
    heading = np.arctan2(by - position[1], bx - position[0]) + np.radians(60.0)
    elevation = np.radians(35.0)
    offset = distance * np.array([np.cos(elevation) * np.cos(heading),
                                  np.cos(elevation) * np.sin(heading), np.sin(elevation)])
    return position + offset, position.copy()


class RenderThread:
    """One thread that owns a :class:`WorldRenderer`; :meth:`call` runs a function on it
    there and waits for the result (at most ``timeout`` s)."""

    def __init__(self, world: World) -> None:
        self.intrinsics = world.config.intrinsics
        self._jobs: queue.Queue[tuple[Callable[[WorldRenderer], object], Future] | None] = (
            queue.Queue())
        self._ready: Future[None] = Future()
        self._thread = threading.Thread(target=self._run, args=(world,), daemon=True,
                                        name="sim-world-render")
        self._thread.start()
        self._ready.result(timeout=60.0)

    def _run(self, world: World) -> None:
        try:
            renderer = WorldRenderer(world)
        except Exception as exc:  # noqa: BLE001 - handed to the waiting caller
            self._ready.set_exception(exc)
            return
        self._ready.set_result(None)
        try:
            while (job := self._jobs.get()) is not None:
                fn, future = job
                if future.set_running_or_notify_cancel():
                    try:
                        future.set_result(fn(renderer))
                    except Exception as exc:  # noqa: BLE001
                        future.set_exception(exc)
        finally:
            renderer.close()

    def call(self, fn: Callable[[WorldRenderer], T], timeout: float = 30.0) -> T:
        """``fn(renderer)`` run on the render thread; its result."""
        future: Future[T] = Future()
        self._jobs.put((fn, future))  # type: ignore[arg-type]
        return future.result(timeout=timeout)

    def close(self) -> None:
        """Stop the thread and release the renderer (idempotent)."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join(timeout=10.0)
