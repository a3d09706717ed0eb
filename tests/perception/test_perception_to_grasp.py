"""Perception feeds the planner: grasps planned on the reconstructed box match those planned
on its true surface (issue: position within 10 mm, axes within 15°)."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.planner import plan
from perception.cloud import Roi
from perception.pipeline import build_model
from sim_stubs.objects import builtin_object

pytestmark = pytest.mark.slow
COS15 = np.cos(np.radians(15.0))


def _same(a, b) -> bool:
    return bool(np.linalg.norm(a.pose[:3, 3] - b.pose[:3, 3]) <= 0.010
                and abs(a.pose[:3, 0] @ b.pose[:3, 0]) >= COS15  # closing axis, up to sign
                and a.pose[:3, 2] @ b.pose[:3, 2] >= COS15)  # approach


def test_grasps_on_the_reconstruction_match_those_on_the_true_box(box_orbit):
    c = box_orbit
    model = build_model(c.images, c.names, c.intrinsics, c.poses, Roi((0.0, 0.0, 0.03), 0.11))
    seen = plan(model.cloud, table=0.0, top=10)
    truth = plan(builtin_object("box").surface(20000, seed=0), table=0.0, top=10)
    assert seen.grasps and truth.grasps
    # the best grasp on what the robot saw is one of the best on the true box, and back
    assert any(_same(seen.grasps[0], g) for g in truth.grasps)
    assert any(_same(truth.grasps[0], g) for g in seen.grasps)
    # a grasp from above across the 30 mm width, near the middle: the paper's answer
    best = seen.grasps[0]
    assert best.pose[2, 2] < -0.95 and abs(best.pose[0, 0]) > 0.95
    assert abs(best.pose[1, 3]) < 0.010 and best.width == pytest.approx(0.030, abs=0.007)


def test_grasps_on_the_reconstructed_container_match_those_on_its_true_surface(container_orbit):
    # a body of revolution: the best grasps differ only by the turn about its axis, so
    # compare what does not depend on it: width, height, distance from the axis, approach
    c = container_orbit
    model = build_model(c.images, c.names, c.intrinsics, c.poses, Roi((0.0, 0.0, 0.045), 0.09),
                        table=(0.0, 0.0, 1.0, 0.0))
    seen = plan(model.cloud, table=0.0, top=10)
    truth = plan(builtin_object("container").surface(20000, seed=0), table=0.0, top=10)
    assert seen.grasps and truth.grasps

    def invariants(g) -> np.ndarray:
        origin = g.pose[:3, 3]
        return np.array([g.width, origin[2], np.hypot(origin[0], origin[1]), g.pose[2, 2]])

    best = invariants(seen.grasps[0])
    tolerance = np.array([0.006, 0.010, 0.010, np.sin(np.radians(15.0))])
    assert any((np.abs(best - invariants(g)) <= tolerance).all() for g in truth.grasps)
    best_true = invariants(truth.grasps[0])
    assert any((np.abs(best_true - invariants(g)) <= tolerance).all() for g in seen.grasps)
