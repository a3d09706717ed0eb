"""Fusion, normals, coverage and the known table plane on constructed clouds (fast)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from perception.cloud import refine_table
from perception.coverage import coverage
from perception.dense import DensePoints
from perception.fusion import (
    FusedPoints,
    FusionOptions,
    consistent,
    fuse,
    surface_normals,
    surface_thickness,
)
from perception.geometry import CameraIntrinsics, look_at

K = CameraIntrinsics.default(160, 120)


def _wall_views(n: int = 5) -> np.ndarray:
    """Cameras 0.3 m in front of the wall x = 0 (on its −x side), looking at it."""
    eyes = [(-0.3, 0.04 * (i - n // 2), 0.02 * (i % 2)) for i in range(n)]
    return np.concatenate([look_at(e, (0.0, 0.0, 0.0)) for e in eyes])


def _depth(points: np.ndarray, pose: np.ndarray, scale: float = 0.5) -> np.ndarray:
    from perception.dense import _depth_map
    from perception.geometry import invert_pose

    cam_from_world = invert_pose(pose)
    cam = points @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    return _depth_map(cam, K.matrix, K.width, K.height, scale)


def test_points_floating_in_front_of_what_other_views_see_are_dropped():
    rng = np.random.default_rng(0)
    poses = _wall_views()
    wall = np.column_stack([np.zeros(20000), rng.uniform(-0.08, 0.08, (20000, 2))])
    # every view saw the wall; view 0 also produced a fringe 6 mm in front of it
    fringe = np.column_stack([np.full(300, -0.006), rng.uniform(-0.02, 0.02, (300, 2))])
    points = np.concatenate([wall, wall + rng.normal(0, 2e-4, wall.shape), fringe])
    view = np.concatenate([np.zeros(20000, int), np.ones(20000, int), np.zeros(300, int)])
    normals = np.tile([-1.0, 0.0, 0.0], (len(points), 1))
    depths = {v: _depth(points[view == v], poses[v]) for v in (0, 1)}
    depths[2] = _depth(wall, poses[2])
    dense = DensePoints(points, normals, view, depths)
    keep = consistent(dense, poses, K.matrix, K.width, K.height, FusionOptions())
    assert keep[:40000].mean() > 0.95  # the wall stays
    assert keep[40000:].mean() < 0.05  # the fringe goes


def test_plane_fit_normals_beat_noisy_stereo_normals_and_face_the_cameras():
    rng = np.random.default_rng(1)
    n = 30000
    # two faces of a box meeting at an edge along z: x = 0 (normal −x) and y = 0 (normal −y)
    a = np.column_stack([np.zeros(n), rng.uniform(0, 0.04, n), rng.uniform(0, 0.04, n)])
    b = np.column_stack([rng.uniform(0, 0.04, n), np.zeros(n), rng.uniform(0, 0.04, n)])
    points = np.concatenate([a, b]) + rng.normal(0, 1e-4, (2 * n, 3))
    truth = np.concatenate([np.tile([-1.0, 0, 0], (n, 1)), np.tile([0, -1.0, 0], (n, 1))])
    noisy = truth + rng.normal(0, 0.15, truth.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    rays = truth + rng.normal(0, 0.3, truth.shape)  # roughly towards the cameras
    fused = FusedPoints(points, noisy, rays, {})
    sample = rng.choice(2 * n, 2000, replace=False)
    for method in ("pca", "pca-edge"):
        normals = surface_normals(points[sample], noisy[sample], fused,
                                  FusionOptions(normals=method))
        cosine = np.einsum("ij,ij->i", normals, truth[sample])
        assert (cosine > 0).all()  # outward
        stereo = np.einsum("ij,ij->i", noisy[sample], truth[sample])
        assert np.median(np.arccos(np.clip(cosine, -1, 1))) < 0.5 * np.median(np.arccos(stereo))
    near_edge = np.minimum(points[sample, 0], points[sample, 1]) < 0.003
    edge = surface_normals(points[sample], noisy[sample], fused, FusionOptions(normals="pca-edge"))
    plain = surface_normals(points[sample], noisy[sample], fused, FusionOptions(normals="pca"))
    angle = {name: np.arccos(np.clip(np.einsum("ij,ij->i", v[near_edge], truth[sample][near_edge]),
                                     -1, 1)) for name, v in (("edge", edge), ("plain", plain))}
    assert np.percentile(angle["edge"], 90) < np.percentile(angle["plain"], 90)
    assert np.array_equal(surface_normals(points[:10], noisy[:10], fused,
                                          FusionOptions(normals="stereo")), noisy[:10])


def test_fuse_averages_on_the_voxel_grid_and_keeps_unit_normals():
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 0.01, (5000, 3))
    normals = np.tile([0.0, 0.0, 1.0], (5000, 1))
    dense = DensePoints(points, normals, np.zeros(5000, int))
    fused = fuse(dense, look_at((0.0, -0.3, 0.3), (0.0, 0.0, 0.0)), K.matrix, K.width, K.height,
                 FusionOptions(consistency=False, voxel=0.002))
    assert len(fused.points) <= 125 and fused.counts["voxels"] == len(fused.points)
    assert np.allclose(np.linalg.norm(fused.normals, axis=1), 1)
    assert np.allclose(np.linalg.norm(fused.rays, axis=1), 1)


def test_coverage_is_the_filled_share_of_the_outline():
    rng = np.random.default_rng(3)
    direction = rng.normal(size=(40000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    sphere = 0.04 * direction
    poses = np.concatenate([look_at(0.3 * np.array([np.cos(a), np.sin(a), 0.3]), (0, 0, 0))
                            for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)])
    k = CameraIntrinsics.default()
    whole = coverage(sphere, direction, poses, k.matrix, k.width, k.height)
    assert whole > 0.9
    band = np.abs(direction[:, 2]) > 0.4  # a hole all round the middle
    part = coverage(sphere[band], direction[band], poses, k.matrix, k.width, k.height)
    assert part < 0.75 * whole
    assert coverage(sphere[:2], direction[:2], poses, k.matrix, k.width, k.height) == 0.0


def test_known_table_plane_is_refined_on_nearby_points_or_kept():
    rng = np.random.default_rng(4)
    table = np.column_stack([rng.uniform(-0.1, 0.1, (5000, 2)), 0.0012 + rng.normal(0, 3e-4, 5000)])
    up = np.tile([0.0, 0.0, 1.0], (5000, 1))
    refined = refine_table(table, up, (0.0, 0.0, 1.0, 0.0))
    assert abs(-refined.plane[3] - 0.0012) < 1e-4 and refined.sigma < 5e-4
    # the data disagree (a box top 30 mm up, nothing near the given plane): keep the plane
    top = table + [0, 0, 0.03]
    kept = refine_table(top, up, (0.0, 0.0, 2.0, 0.0))
    assert np.allclose(kept.plane, (0.0, 0.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="table plane"):
        refine_table(table, up, (0.0, 0.0, 0.0, 1.0))


def test_perception_library_and_benchmark_do_not_import_the_simulator():
    code = ("import sys, pkgutil, importlib, perception\n"
            "for m in pkgutil.walk_packages(perception.__path__, 'perception.'):\n"
            "    importlib.import_module(m.name)\n"
            "import perception.bench.__main__\n"
            "bad = [m for m in sys.modules if m.startswith(('sim_stubs', 'mujoco'))]\n"
            "assert not bad, bad\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr


def test_no_consistent_point_gives_an_empty_fusion_not_a_crash():
    """Dense points that no other view's depth supports (the other views matched
    nothing there) fuse into an empty cloud, which the clean-up then refuses with its
    reason (was: numpy's "zero-size array to reduction operation minimum")."""
    poses = _wall_views(3)
    pts = np.column_stack([np.zeros(50), np.linspace(-0.02, 0.02, 50), np.zeros(50)])
    nothing = np.full((K.height // 2, K.width // 2), np.inf, np.float32)
    dense = DensePoints(pts, np.tile([-1.0, 0.0, 0.0], (50, 1)), np.zeros(50, np.int64),
                        {0: nothing, 1: nothing, 2: nothing})
    fused = fuse(dense, poses, K.matrix, K.width, K.height, FusionOptions())
    assert len(fused.points) == 0 and fused.counts["consistent"] == 0


def _grazing_case(height: float) -> tuple[DensePoints, np.ndarray]:
    """A wall patch x = 0 around ``height`` (m) above the table z = 0, seen squarely by
    views 0 and 1 (which agree on it: one support each) and at 80° by view 2, whose depth
    map saw a surface 10 mm behind all of it (the table past a limb it did not match)."""
    rng = np.random.default_rng(7)
    slant = np.radians(80.0)
    poses = np.concatenate([look_at((-0.3, 0.0, height), (0.0, 0.0, height)),
                            look_at((-0.3, 0.03, height), (0.0, 0.0, height)),
                            look_at((-0.3 * np.cos(slant), -0.3 * np.sin(slant), height),
                                    (0.0, 0.0, height))])
    patch = np.column_stack([np.zeros(3000), rng.uniform(-0.01, 0.01, 3000),
                             height + rng.uniform(-0.002, 0.002, 3000)])
    points = np.concatenate([patch, patch])
    view = np.concatenate([np.zeros(3000, int), np.ones(3000, int)])
    normals = np.tile([-1.0, 0.0, 0.0], (len(points), 1))
    depths = {0: _depth(patch, poses[0]), 1: _depth(patch, poses[1])}
    cam_from_world = np.linalg.inv(poses[2])
    farthest = (patch @ cam_from_world[:3, :3].T + cam_from_world[:3, 3])[:, 2].max()
    depths[2] = np.full_like(depths[0], farthest + 0.010)
    return DensePoints(points, normals, view, depths), poses


def test_a_view_the_point_does_not_face_cannot_veto_it_except_beside_the_table():
    """Only views the point's normal faces within ``facing_angle`` may count against it
    (a grazing view's depth there is unreliable); within ``strict_height`` of the table
    every view may (the corner where a face meets the table is what the check is for)."""
    options = FusionOptions(check_views=2)
    high, poses = _grazing_case(0.05)
    kept = consistent(high, poses, K.matrix, K.width, K.height, options, (0.0, 0.0, 1.0, 0.0))
    assert kept[:3000].mean() > 0.9
    strict = replace(options, facing_angle=np.pi)  # the check before: every view vetoes
    assert consistent(high, poses, K.matrix, K.width, K.height, strict)[:3000].mean() < 0.1
    low, poses = _grazing_case(0.004)
    kept = consistent(low, poses, K.matrix, K.width, K.height, options, (0.0, 0.0, 1.0, 0.0))
    assert kept[:3000].mean() < 0.1


def test_a_thick_noisy_cloud_reads_as_less_covered_than_a_thin_one():
    """Only points on a thin local surface fill the outline when ``reliable`` is given:
    stereo noise of a weakly textured object blankets the outline without lying on it."""
    rng = np.random.default_rng(8)
    direction = rng.normal(size=(40000, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    poses = np.concatenate([look_at(0.3 * np.array([np.cos(a), np.sin(a), 0.3]), (0, 0, 0))
                            for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)])
    k = CameraIntrinsics.default()
    thin = 0.04 * direction + rng.normal(0, 1e-4, (40000, 1)) * direction
    noisy = direction[:, 0] > 0.2  # one side is stereo noise ±2 mm along the normal
    thick = thin + np.where(noisy[:, None], rng.normal(0, 2e-3, (40000, 1)) * direction, 0)
    scores = []
    for cloud in (thin, thick):
        fused = FusedPoints(cloud, direction, direction, {})
        spread = surface_thickness(cloud, direction, fused)
        scores.append(coverage(cloud, direction, poses, k.matrix, k.width, k.height,
                               reliable=spread < 5e-4))
        assert coverage(cloud, direction, poses, k.matrix, k.width, k.height) > 0.9
    assert scores[0] > 0.9 and scores[1] < 0.8 * scores[0]
