"""Camera conventions pinned against the renderer: OpenCV axes vs MuJoCo's, pixel centres,
principal point off centre, fx ≠ fy, depth along the optical axis."""

from __future__ import annotations

import numpy as np
import pytest

from perception.evaluation import surface_distance
from perception.geometry import CameraIntrinsics, look_at
from sim_stubs.scene import Scene, SceneConfig

# deliberately asymmetric: a sign or half-pixel slip shows up as millimetres of error
CAMERA = CameraIntrinsics(200, 150, 190.0, 175.0, 107.3, 68.2)


@pytest.fixture(scope="module")
def scene():
    with Scene(SceneConfig("box", texture_size=64), CAMERA) as s:
        yield s


@pytest.mark.parametrize("eye", [(0.22, 0.1, 0.16), (-0.1, -0.25, 0.12), (0.05, 0.02, 0.3)])
def test_depth_back_projects_onto_the_true_surface(scene, eye):
    pose = look_at(eye, (0.004, -0.01, 0.03))[0]
    depth = scene.render_depth(pose)
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    cam = np.column_stack([(u - CAMERA.cx) / CAMERA.fx * z, (v - CAMERA.cy) / CAMERA.fy * z, z])
    world = cam @ pose[:3, :3].T + pose[:3, 3]
    on_object = world[:, 2] > 0.002
    assert on_object.sum() > 500
    distance, _ = surface_distance(world[on_object], scene.object_surface(200000))
    assert np.median(distance) < 0.0002
    assert np.percentile(distance, 95) < 0.001
    off_box = (np.abs(world[:, 0]) > 0.017) | (np.abs(world[:, 1]) > 0.062)
    assert np.abs(world[off_box, 2]).max() < 0.0005  # the table top is z = 0


def test_half_pixel_or_axis_flip_would_be_caught(scene):
    pose = look_at((0.22, 0.1, 0.16), (0.0, 0.0, 0.03))[0]
    depth = scene.render_depth(pose)
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    surface = scene.object_surface(200000)

    def error(du: float, dv: float, flip: bool) -> float:
        y = (v - CAMERA.cy + dv) / CAMERA.fy * z
        cam = np.column_stack([(u - CAMERA.cx + du) / CAMERA.fx * z, -y if flip else y, z])
        world = cam @ pose[:3, :3].T + pose[:3, 3]
        return float(np.median(surface_distance(world[world[:, 2] > 0.002], surface)[0]))

    exact = error(0, 0, False)
    assert error(0.5, 0.5, False) > exact * 1.2
    assert error(0, 0, True) > 10 * exact


def test_projection_of_true_points_lands_on_the_object_in_the_colour_image():
    with Scene(SceneConfig("box", textured=False), CAMERA) as s:
        pose = look_at((0.2, -0.12, 0.14), (0.0, 0.0, 0.03))[0]
        image = s.render(pose).astype(int)
        depth = s.render_depth(pose)
    table_colour = np.array([0.55, 0.55, 0.58]) * 255
    object_colour = np.array([0.75, 0.72, 0.68]) * 255
    cam_from_world = np.linalg.inv(pose)
    # a point at the centre of the box's +x face projects onto object pixels
    point = cam_from_world[:3, :3] @ [0.015, 0.0, 0.03] + cam_from_world[:3, 3]
    u, v = CAMERA.fx * point[0] / point[2] + CAMERA.cx, CAMERA.fy * point[1] / point[2] + CAMERA.cy
    assert abs(depth[round(v), round(u)] - point[2]) < 0.0005
    colour = image[round(v), round(u)]
    # shading changes brightness, not the hue ratio; the object is warmer than the table
    assert colour[0] > colour[2] and (object_colour[0] - object_colour[2]) > 0 > (
        table_colour[0] - table_colour[2])
