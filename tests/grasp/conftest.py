"""Shared fixtures for the planner tests: the paper's shapes, planned once per session."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.planner import plan
from grasp.shapes import make_shape


@pytest.fixture(scope="session")
def box_cloud():
    return make_shape("box")


@pytest.fixture(scope="session")
def box_plan(box_cloud):
    return plan(box_cloud, table=0.0)


@pytest.fixture(scope="session")
def grasp_profile():
    """Best F per voxel column y (m) for grasps from straight above, as a function."""
    return _top_grasp_profile


def _top_grasp_profile(name: str, noise: str, seed: int) -> dict[float, float]:
    """Best F per voxel column y (m) for grasps from straight above (Fig. 6/7)."""
    from grasp.bench import top_profile

    result = plan(make_shape(name, noise=noise, seed=seed), table=0.0, top=1_000_000,
                  exhaustive=True)
    return {y: (np.inf if f is None else f) for y, f in top_profile(result)}
