"""Whatever valid cloud comes in, the planner answers: grasps or a reason, never a crash."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grasp.cloud import OrientedCloud
from grasp.planner import plan


@st.composite
def clouds(draw):
    n = draw(st.integers(10, 400))
    seed = draw(st.integers(0, 2**32 - 1))
    size = draw(st.sampled_from([0.0, 1e-4, 0.01, 0.05, 0.12, 0.4]))
    shape = draw(st.sampled_from(["cube", "plane", "line", "point", "sphere"]))
    rng = np.random.default_rng(seed)
    points = rng.uniform(-size, size, size=(n, 3))
    if shape == "plane":
        points[:, 2] = 0.0
    elif shape == "line":
        points[:, 1:] = 0.0
    elif shape == "point":
        points[:] = points[0]
    normals = rng.normal(size=(n, 3))
    if shape == "sphere":
        normals = points - points.mean(axis=0) + 1e-6
    if draw(st.booleans()):
        normals[:] = normals[0]  # all the same way
    return OrientedCloud(points + [0, 0, 0.05], normals)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cloud=clouds(), table=st.sampled_from([None, 0.0, 0.05]),
       gravity=st.sampled_from([(0, 0, -1), (0.3, 0.1, -1), (1, 0, 0)]))
def test_any_valid_cloud_gets_grasps_or_a_reason(cloud, table, gravity):
    result = plan(cloud, table=table, gravity=gravity)
    assert (len(result.grasps) > 0) == (result.reason is None)
    assert result.model.solid_voxels >= result.model.voxels
    for g in result.grasps:
        assert np.isfinite(g.pose).all() and np.isfinite(g.score)
        assert np.allclose(g.pose[:3, :3].T @ g.pose[:3, :3], np.eye(3), atol=1e-9)


def test_a_cloud_whose_normals_cancel_gets_a_reason():
    points = np.zeros((20, 3))
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0]] * 10)
    result = plan(OrientedCloud(points, normals))
    assert result.grasps == () and result.model.voxels == 0
    assert "no surface voxel" in result.reason
