"""Clean-up on constructed clouds: table plane removed, outliers removed, cluster kept."""

from __future__ import annotations

import numpy as np
import pytest

from perception.cloud import CleanupError, Roi, clean_cloud, find_table
from sim_stubs.objects import box_mesh


def _scene(rng: np.random.Generator, table_z: float = 0.0, table_sigma: float = 0.0003):
    box = box_mesh(0.03, 0.12, 0.06, z0=table_z).surface(30000, seed=3, min_z=table_z + 1e-4)
    n_table = 40000
    table = np.column_stack([rng.uniform(-0.15, 0.15, (n_table, 2)),
                             table_z + rng.normal(0, table_sigma, n_table)])
    table_normals = np.tile([0.0, 0.0, 1.0], (n_table, 1))
    other = box_mesh(0.02, 0.02, 0.04, z0=table_z).surface(3000, seed=4, min_z=table_z + 1e-4)
    other_pts = other.points + [0.0, 0.09, 0.0]  # a second object, 3 cm from the box
    outliers = rng.uniform([-0.1, -0.1, 0.01], [0.1, 0.1, 0.12], (60, 3))
    outlier_normals = rng.normal(size=(60, 3))
    points = np.concatenate([box.points, table, other_pts, outliers])
    normals = np.concatenate([box.normals, table_normals, other.normals, outlier_normals])
    return points, normals, box


@pytest.mark.parametrize("table_z", [0.0, 0.013])
def test_table_plane_is_found_and_removed(table_z):
    rng = np.random.default_rng(0)
    points, normals, _ = _scene(rng, table_z)
    plane = find_table(points, normals)
    assert plane is not None
    assert np.allclose(plane[:3], [0, 0, 1], atol=0.01) and abs(-plane[3] - table_z) < 0.0005
    result = clean_cloud(points, normals, Roi((0.0, 0.0, table_z + 0.03), 0.12))
    assert result.cloud.points[:, 2].min() > table_z + 0.0015


def test_box_top_is_not_mistaken_for_the_table_when_the_table_is_sparse():
    rng = np.random.default_rng(1)
    points, normals, _ = _scene(rng)
    keep = (points[:, 2] > 1e-3) | (rng.random(len(points)) < 0.02)
    plane = find_table(points[keep], normals[keep])
    assert plane is not None and abs(plane[3]) < 0.0005


def test_outliers_and_the_other_object_are_removed_and_the_box_kept():
    rng = np.random.default_rng(2)
    points, normals, box = _scene(rng)
    result = clean_cloud(points, normals, Roi((0.0, 0.0, 0.03), 0.12))
    pts = result.cloud.points
    inside_box = ((np.abs(pts[:, 0]) <= 0.0155) & (np.abs(pts[:, 1]) <= 0.0605)
                  & (pts[:, 2] <= 0.0605))
    assert inside_box.all()  # no outlier, no point of the other object, no table
    # the box is kept whole: every part of its true surface has a point within 2 mm
    from scipy.spatial import cKDTree

    distance = cKDTree(pts).query(box.points)[0]
    assert np.mean(distance < 0.002) > 0.99
    # normals survive the voxel thinning as unit outward vectors
    _, index = cKDTree(box.points).query(pts)
    assert np.median(np.einsum("ij,ij->i", result.cloud.normals, box.normals[index])) > 0.99


def test_roi_crop_and_empty_results_raise_clean_errors():
    rng = np.random.default_rng(3)
    points, normals, _ = _scene(rng)
    with pytest.raises(CleanupError, match="region of interest"):
        clean_cloud(points, normals, Roi((1.0, 1.0, 1.0), 0.05))
    table_only = points[:, 2] < 0.0005
    with pytest.raises(CleanupError, match="above the table"):
        clean_cloud(points[table_only], normals[table_only], Roi((0.0, 0.0, 0.0), 0.1))


def test_a_noisy_table_is_fitted_through_its_middle_and_removed_whole_the_same_each_time():
    # dense stereo gives a table several tenths of a millimetre thick: the plane must lie
    # in the middle of it (not at its lower face) and no table point may stay with the box
    rng = np.random.default_rng(4)
    points, normals, box = _scene(rng, table_sigma=0.0007)
    roi = Roi((0.0, 0.0, 0.03), 0.12)
    plane = find_table(points, normals)
    assert plane is not None and abs(plane[3]) < 0.0002
    first = clean_cloud(points, normals, roi)
    table_like = (first.cloud.points[:, 2] < 0.002) & (first.cloud.normals[:, 2] > 0.9)
    assert not table_like.any()
    again = clean_cloud(points, normals, roi)
    assert np.array_equal(first.cloud.points, again.cloud.points)
