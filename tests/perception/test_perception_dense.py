"""Dense stereo of pairs a wrist takes: one view above the other, or turned about the
optical axis against it (the orbit's views differ in the wrist's roll)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from perception.dense import DenseOptions, sgbm_points
from perception.sfm import reconstruct
from sim_stubs.scene import Scene, SceneConfig

TURN = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # a quarter, clockwise


@pytest.fixture(scope="module")
def pair(box_orbit):
    """The sparse model of the box orbit's first 6 views, its centre, and the distance
    of points to the box's true surface."""
    c = box_orbit
    model = reconstruct(c.images[:6], c.names[:6], c.intrinsics, c.poses[:6])
    with Scene(SceneConfig("box", texture_size=64), c.intrinsics) as scene:
        surface = cKDTree(scene.object_surface(100000, include_bottom=False).points)
    return model, list(c.images[:6]), (np.array([0.0, 0.0, 0.03]), 0.11), surface


def _error(surface: cKDTree, points: np.ndarray) -> float:
    """Median distance (m) of one pair's raw points above the table (z > 3 mm) from the
    true surface."""
    return float(np.median(surface.query(points[points[:, 2] > 0.003])[0]))


def _turned(model, images):
    """The same scene with every camera turned a quarter about its axis (image, pose and
    intrinsics together: the views see exactly what they saw)."""
    poses = model.poses.copy()
    poses[:, :3, :3] = model.poses[:, :3, :3] @ TURN.T
    imgs = [np.ascontiguousarray(cv2.rotate(im, cv2.ROTATE_90_CLOCKWISE)) for im in images]
    k = model.intrinsics
    k = type(k)(k.height, k.width, k.fy, k.fx, k.height - 1 - k.cy, k.cx)
    return replace(model, poses=poses, intrinsics=k), imgs


def test_a_vertical_baseline_gives_the_same_surface_as_the_horizontal_one(pair):
    model, images, focus, surface = pair
    flat = sgbm_points(model, images, 0, 2, DenseOptions(), focus)
    assert flat is not None and len(flat.points) > 1000
    upright, turned_images = _turned(model, images)
    steep = sgbm_points(upright, turned_images, 0, 2, DenseOptions(), focus)
    assert steep is not None and len(steep.points) > 0.5 * len(flat.points)
    # raw pair points, before fusion checks them across views: as good as the flat pair's
    assert _error(surface, steep.points) < _error(surface, flat.points) + 0.001
    # the depth map kept for fusion is that of the view as it was taken
    depth = next(iter(steep.depths.values()))
    assert depth.shape == (round(upright.intrinsics.height * 0.5),
                           round(upright.intrinsics.width * 0.5))


def test_views_turned_half_a_turn_against_each_other_still_match(pair):
    """OpenCV's rectification zooms tens of times into such a pair (alpha = 0); the
    pair is matched at the images' own focal length instead."""
    model, images, focus, surface = pair
    flat = sgbm_points(model, images, 0, 2, DenseOptions(), focus)
    poses = model.poses.copy()
    poses[2, :3, :3] = model.poses[2, :3, :3] @ np.diag([-1.0, -1.0, 1.0])
    rolled = list(images)
    rolled[2] = np.ascontiguousarray(cv2.rotate(images[2], cv2.ROTATE_180))
    mixed = sgbm_points(replace(model, poses=poses), rolled, 0, 2, DenseOptions(), focus)
    assert mixed is not None and len(mixed.points) > 0.5 * len(flat.points)
    assert _error(surface, mixed.points) < _error(surface, flat.points) + 0.001
