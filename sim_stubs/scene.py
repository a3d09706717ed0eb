"""The rendered world: a table, one textured object, lights and a pinhole camera (MuJoCo).

This is the seed of the simulated world (arm, base and physics come later): it owns one
MuJoCo model and renders colour and depth images from any camera pose, headless on the
CPU (``MUJOCO_GL`` defaults to ``egl``; ``osmesa`` works too).

Conventions
-----------
- World frame REP-103 (z up), metres; the table top is z = 0, the object stands on it,
  centred on the origin (see :mod:`sim_stubs.objects`).
- Camera poses are ``world_from_camera`` 4×4 with OpenCV axes (z forward, x right, y down)
  and intrinsics are OpenCV's (first pixel centre at (0, 0)), as everywhere in
  :mod:`perception.geometry`. MuJoCo's cameras look down −z with +y up, so the model camera
  gets R_world_cam(MuJoCo) = R_world_cam(OpenCV) · diag(1, −1, −1); its sensor is set so
  that the rendered image follows the given fx, fy, cx, cy exactly.
- Depth images are in metres along the optical axis (the OpenCV z of the point), not along
  the ray; pixels that see nothing hold ``inf``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from dataclasses import dataclass  # noqa: E402
from types import TracebackType  # noqa: E402

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from grasp.cloud import OrientedCloud  # noqa: E402
from perception.geometry import CameraIntrinsics, as_pose  # noqa: E402
from sim_stubs.objects import ObjectMesh, builtin_object  # noqa: E402
from sim_stubs.textures import TEXTURE_LEVELS, object_texture, table_texture  # noqa: E402

TABLE_SIZE = 0.8
"""Edge of the square table top (m), centred on the origin."""

_OPENCV_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class SceneConfig:
    """What the world holds: the object (a built-in name or a mesh), whether it and the
    table are textured at all (False: both plain), the texture seed, the atlas resolution
    (texels per side), the object's texture level (:data:`sim_stubs.textures.TEXTURE_LEVELS`)
    and whether the table keeps its wood texture when the object has none."""

    obj: str | ObjectMesh = "box"
    textured: bool = True
    seed: int = 0
    texture_size: int = 2048
    texture: str = "rich"
    table_textured: bool = True

    def __post_init__(self) -> None:
        if self.texture not in TEXTURE_LEVELS:
            raise ValueError(f"unknown texture level '{self.texture}' "
                             f"(one of {', '.join(TEXTURE_LEVELS)})")


def _floats(values: NDArray[np.float64]) -> str:
    return " ".join(f"{v:.7g}" for v in np.asarray(values).ravel())


def _mesh_xml(name: str, mesh: ObjectMesh) -> str:
    uv = mesh.uv.copy()
    return (f'<mesh name="{name}" vertex="{_floats(mesh.vertices)}" '
            f'face="{" ".join(str(int(i)) for i in mesh.faces.ravel())}" '
            f'texcoord="{_floats(uv)}" inertia="shell"/>')


def _table_mesh() -> ObjectMesh:
    h = TABLE_SIZE / 2
    vertices = np.array([[-h, -h, 0.0], [h, -h, 0.0], [-h, h, 0.0], [h, h, 0.0]])
    return ObjectMesh("table", vertices, np.array([[0, 1, 3], [0, 3, 2]]),
                      np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float))


class Scene:
    """A MuJoCo world with one object on a table, rendered through an OpenCV camera.

    Use as a context manager (or call :meth:`close`): the renderer holds an OpenGL context.
    """

    def __init__(self, config: SceneConfig = SceneConfig(),
                 intrinsics: CameraIntrinsics | None = None) -> None:
        self.config = config
        self.intrinsics = intrinsics or CameraIntrinsics.default()
        self.mesh = config.obj if isinstance(config.obj, ObjectMesh) else builtin_object(config.obj)
        k = self.intrinsics
        assets: dict[str, bytes] = {}
        object_plain = not config.textured or config.texture == "none"
        table_plain = not config.textured or (object_plain and not config.table_textured)
        materials = ""
        if object_plain:
            materials += '<material name="m_obj" rgba="0.75 0.72 0.68 1" specular="0"/>'
        else:
            assets["object.png"] = cv2.imencode(".png", object_texture(
                config.texture, config.texture_size, config.seed)[..., ::-1])[1].tobytes()
            materials += ('<texture name="t_obj" type="2d" file="object.png"/>'
                          '<material name="m_obj" texture="t_obj" specular="0" shininess="0"/>')
        if table_plain:
            materials += '<material name="m_table" rgba="0.55 0.55 0.58 1" specular="0"/>'
        else:
            assets["table.png"] = cv2.imencode(
                ".png", table_texture(config.texture_size, config.seed + 1)[..., ::-1])[1].tobytes()
            materials += ('<texture name="t_table" type="2d" file="table.png"/>'
                          '<material name="m_table" texture="t_table" specular="0" '
                          'shininess="0"/>')
        xml = f"""
<mujoco model="perception_scene">
  <visual>
    <global offwidth="{max(k.width, 64)}" offheight="{max(k.height, 64)}"/>
    <headlight active="0"/>
    <quality shadowsize="0"/>
    <map znear="0.005" zfar="20"/>
  </visual>
  <asset>
    {materials}
    {_mesh_xml("object", self.mesh)}
    {_mesh_xml("table", _table_mesh())}
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.55 0.55 0.55"
           ambient="0.45 0.45 0.45" castshadow="false"/>
    <light directional="true" pos="0 0 3" dir="-0.4 -0.3 -1" diffuse="0.3 0.3 0.3"
           castshadow="false"/>
    <geom name="table" type="mesh" mesh="table" material="m_table" contype="0" conaffinity="0"/>
    <geom name="object" type="mesh" mesh="object" material="m_obj" contype="0" conaffinity="0"/>
    <camera name="eye" pos="0 0 1" resolution="{k.width} {k.height}"
            sensorsize="{k.width} {k.height}" focalpixel="{k.fx} {k.fy}"
            principalpixel="{(k.width - 1) / 2 - k.cx} {(k.height - 1) / 2 - k.cy}"/>
  </worldbody>
</mujoco>"""
        self.model = mujoco.MjModel.from_xml_string(xml, assets)
        self.data = mujoco.MjData(self.model)
        self._renderer: mujoco.Renderer | None = mujoco.Renderer(self.model, k.height, k.width)

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Release the OpenGL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _place_camera(self, world_from_camera: NDArray[np.float64]) -> mujoco.Renderer:
        if self._renderer is None:
            raise RuntimeError("scene is closed")
        pose = as_pose(world_from_camera, "camera pose")
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, (pose[:3, :3] @ _OPENCV_TO_MUJOCO).ravel())
        self.model.cam_pos[0] = pose[:3, 3]
        self.model.cam_quat[0] = quat
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=0)
        return self._renderer

    def render(self, world_from_camera: NDArray[np.float64]) -> NDArray[np.uint8]:
        """Colour image (H×W×3 RGB uint8) seen from ``world_from_camera``."""
        renderer = self._place_camera(world_from_camera)
        return renderer.render().copy()

    def render_depth(self, world_from_camera: NDArray[np.float64]) -> NDArray[np.float32]:
        """Depth along the optical axis (m, H×W float32; ``inf`` where nothing is seen)."""
        renderer = self._place_camera(world_from_camera)
        renderer.enable_depth_rendering()
        try:
            depth = renderer.render().astype(np.float32)
        finally:
            renderer.disable_depth_rendering()
        depth[depth >= 0.99 * self.model.vis.map.zfar * self.model.stat.extent] = np.inf
        return depth

    def object_surface(self, count: int = 20000, seed: int = 0, *, include_bottom: bool = True
                       ) -> OrientedCloud:
        """Ground truth: the object's true surface as ``count`` oriented points (world
        frame, outward normals), optionally without the face standing on the table."""
        return self.mesh.surface(count, seed, min_z=None if include_bottom else 1e-4)
