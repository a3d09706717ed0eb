"""Clouds as a robot sees them: the visible surface of a posed object, with the paper's noise
and the table cut (docs/method.md, "The physics lift test").

Cameras orbit the object (rings at several elevations, as the wrist camera does); a surface
point is seen when it faces at least ``min_views`` cameras and nothing — the object itself
or the table z = 0 — lies between. MuJoCo's ray caster does the occlusion test, one
``mj_multiRay`` per camera over all points. The face on the table is never seen.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.cloud import OrientedCloud
from grasp.shapes import paper_noise
from sim_stubs.physics.mjcf import scene_xml
from sim_stubs.physics.objects import PhysObject, object_mjcf, sample_surface
from sim_stubs.physics.parts import quat_matrix

Array = NDArray[np.float64]

POINTS_PER_M2 = 330_000.0
"""The paper's density: 8,400 oriented points on the 0.0252 m² box."""
TABLE_CUT = 0.004
"""Points lower than this above the table are cut with it (m), as the perception clean-up
does: the paper's noise spreads the table's points that far."""


def orbit_cameras(centre: ArrayLike, radius: float = 0.30,
                  elevations: tuple[float, ...] = (0.35, 0.8, 1.25), per_ring: int = 12
                  ) -> Array:
    """Camera positions (K×3, m) on rings around ``centre`` at ``elevations`` (rad)."""
    c = np.asarray(centre, dtype=float)
    out = []
    for el in elevations:
        for k in range(per_ring):
            az = 2 * math.pi * (k + 0.5 * (el > 0.5)) / per_ring
            out.append(c + radius * np.array([math.cos(el) * math.cos(az),
                                              math.cos(el) * math.sin(az), math.sin(el)]))
    return np.array(out)


def _pose_to_pos_quat(pose: Array) -> tuple[Array, Array]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
    return pose[:3, 3], np.array([w, x, y, z])


def visible(obj: PhysObject, pose: ArrayLike, points: Array, normals: Array, cameras: Array,
            min_views: int = 2, tolerance: float = 0.001) -> NDArray[np.bool_]:
    """Which of ``points`` (world frame, on the posed object's surface) the cameras see."""
    import mujoco

    pos, quat = _pose_to_pos_quat(np.asarray(pose, dtype=float))
    model = mujoco.MjModel.from_xml_string(
        scene_xml(object_mjcf(obj, "object", pos, quat, free=False)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    views = np.zeros(len(points), dtype=np.int64)
    geomid = np.zeros(len(points), dtype=np.int32)
    dist = np.zeros(len(points))
    for cam in cameras:
        vec = points - cam
        length = np.linalg.norm(vec, axis=1)
        facing = np.einsum("ij,ij->i", normals, -vec) > 0.05 * length
        mujoco.mj_multiRay(model, data, cam, np.ascontiguousarray(vec.reshape(-1)), None, True,
                           -1, geomid, dist, None, len(points), 10.0)
        clear = (dist < 0) | (dist * length >= length - tolerance)
        views += facing & clear
    return views >= min_views


def robot_cloud(obj: PhysObject, pose: ArrayLike, *, seed: int = 0, noise: bool = True,
                table_cut: float = TABLE_CUT, cameras: Array | None = None) -> OrientedCloud:
    """The posed object's cloud as the robot's model gives it (world frame, table z = 0):
    visible surface only, ``POINTS_PER_M2`` of it, the paper's noise, the table cut."""
    obj_pose = np.asarray(pose, dtype=float)
    rng = np.random.default_rng(seed)
    area = sum(p.area() for p in obj.parts)
    n = int(np.clip(area * POINTS_PER_M2 * 1.6, 2000, 40000))  # ~40 % unseen or cut
    if cameras is None:
        cameras = orbit_cameras(obj_pose[:3, 3] + np.array([0, 0, 0.03]))
    cloud = sample_surface(obj, n, seed=int(rng.integers(1 << 31)), pose=obj_pose,
                           visible_from=cameras)
    p, q = cloud.points, cloud.normals
    if noise:
        p, q = paper_noise(p, q, rng)
    keep = p[:, 2] >= table_cut
    return OrientedCloud(p[keep], q[keep])


def pose_matrix(pos: ArrayLike, quat: ArrayLike) -> Array:
    """4×4 from a position (m) and a quaternion (w, x, y, z)."""
    t = np.eye(4)
    t[:3, :3] = quat_matrix(np.asarray(quat, dtype=float))
    t[:3, 3] = pos
    return t
