"""The voxel model of docs/method.md §2 on constructed inputs with exact expectations."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.cloud import OrientedCloud
from grasp.config import PlannerConfig
from grasp.model import build_model
from grasp.shapes import make_shape
from grasp.solid import carve_solid
from grasp.thinning import thin_shell
from grasp.voxelize import SurfaceVoxels, vote_voxels

DOWN = np.array([0.0, 0.0, -1.0])


def _shell(n: int, *, bottom: bool = True, hole: bool = False) -> SurfaceVoxels:
    ijk = np.array([(i, j, k) for i in range(n) for j in range(n) for k in range(n)
                    if min(i, j, k) == 0 or max(i, j, k) == n - 1])
    if not bottom:
        ijk = ijk[(ijk[:, 2] > 0) | (ijk[:, 0] % (n - 1) == 0) | (ijk[:, 1] % (n - 1) == 0)]
    if hole:
        ijk = ijk[~((ijk[:, 0] == n // 2) & (ijk[:, 1] == n // 2) & (ijk[:, 2] == n - 1))]
    centre = ijk - (n - 1) / 2
    normals = np.sign(np.round(centre / ((n - 1) / 2), 6)) * (np.abs(centre) == (n - 1) / 2)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return SurfaceVoxels(0.007, np.zeros(3), ijk, normals)


def test_carving_a_hollow_cube_shell_gives_the_full_solid():
    solid = carve_solid(_shell(6), DOWN)
    assert len(solid) == 6**3
    assert {tuple(v) for v in solid} == {(i, j, k) for i in range(6) for j in range(6)
                                         for k in range(6)}


@pytest.mark.parametrize("kind", ["open bottom", "hole in the top"])
def test_carving_closes_an_open_shell(kind):
    shell = _shell(6, bottom=kind != "open bottom", hole=kind == "hole in the top")
    assert len(shell.ijk) < 6**3 - 4**3  # really open
    solid = carve_solid(shell, DOWN)
    assert len(solid) == 6**3 - (kind == "hole in the top")  # the missing top voxel stays out


def test_carving_keeps_a_concave_notch_empty():
    cloud = make_shape("notched-box")
    model = build_model(cloud, PlannerConfig(), DOWN)
    c = model.solid_centres
    in_notch = (np.abs(c[:, 1]) < 0.006) & (c[:, 2] > 0.045) & (np.abs(c[:, 0]) < 0.008)
    assert not in_notch.any()
    box = build_model(make_shape("box"), PlannerConfig(), DOWN)
    assert model.solid_voxels < box.solid_voxels


def test_box_voxels_match_surface_area_over_voxel_area():
    cloud = make_shape("box")
    model = build_model(cloud, PlannerConfig(), DOWN)
    area = 2 * (0.030 * 0.120 + 0.030 * 0.060 + 0.120 * 0.060)
    expected = area / 0.007**2  # 514
    assert abs(model.voxels - expected) / expected < 0.08
    # the solid is the box's volume in voxels, give or take one layer of quantisation
    cells = np.array([0.030, 0.120, 0.060]) / 0.007
    assert cells.prod() < model.solid_voxels <= (cells + 1).prod()


def test_thinning_collapses_a_10mm_shell_to_one_layer():
    rng = np.random.default_rng(4)
    n = 6000
    xy = rng.uniform(-0.04, 0.04, size=(n, 2))
    z = rng.uniform(-0.005, 0.005, size=n)  # a 10 mm thick plate, normals +z
    points = np.column_stack([xy, z])
    normals = np.tile([0.0, 0.0, 1.0], (n, 1))
    thin, thin_n = thin_shell(points, normals, 0.005, 0.015)
    assert len(thin) < n / 5
    assert np.percentile(np.abs(thin[:, 2]), 95) < 0.0025  # medians land near the mid-plane
    voxels = vote_voxels(thin, thin_n, 0.007)
    assert len(np.unique(voxels.ijk[:, 2])) == 1  # one voxel layer
    assert np.allclose(voxels.normals, [0, 0, 1])


def test_thinning_keeps_facing_walls_apart():
    """Two walls facing the same way 30 mm apart (like a mug's two sides) stay two layers."""
    rng = np.random.default_rng(1)
    yz = rng.uniform(-0.02, 0.02, size=(4000, 2))
    x = np.where(np.arange(4000) % 2 == 0, 0.0, 0.030) + rng.uniform(-0.003, 0.003, 4000)
    thin, _ = thin_shell(np.column_stack([x, yz]), np.tile([1.0, 0, 0], (4000, 1)), 0.005, 0.015)
    assert (np.abs(thin[:, 0]) < 0.004).sum() > 20
    assert (np.abs(thin[:, 0] - 0.03) < 0.004).sum() > 20
    assert not ((thin[:, 0] > 0.006) & (thin[:, 0] < 0.024)).any()


def test_voxel_normals_are_the_normalised_mean():
    points = np.array([[0.001, 0.001, 0.001]] * 10 + [[0.03, 0.03, 0.03]] * 10)
    normals = np.array([[1.0, 0, 0], [0, 1.0, 0]] * 5 + [[0, 0, 1.0]] * 10)
    voxels = vote_voxels(points, normals, 0.007)
    assert len(voxels.ijk) == 2
    assert any(np.allclose(n, [2**-0.5, 2**-0.5, 0]) for n in voxels.normals)


def test_model_is_deterministic_and_symmetric_for_a_symmetric_cloud():
    half = make_shape("box")
    flip = np.array([1.0, -1.0, 1.0])
    cloud = OrientedCloud(np.vstack([half.points, half.points * flip]),
                          np.vstack([half.normals, half.normals * flip]))
    a = build_model(cloud, PlannerConfig(), DOWN)
    b = build_model(OrientedCloud(cloud.points.copy(), cloud.normals.copy()), PlannerConfig(), DOWN)
    assert np.array_equal(a.surface_centres, b.surface_centres)
    mirrored = a.solid_centres * flip
    key = lambda c: {tuple(v) for v in np.round(c * 1e5).astype(int)}  # noqa: E731
    assert key(mirrored) == key(a.solid_centres)
