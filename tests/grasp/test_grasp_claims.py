"""The seed paper's claims end to end (docs/method.md §4, Fig. 6/7), clean and with its noise."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.planner import plan
from grasp.shapes import SHAPES, make_shape

BESIDE = (0.010, 0.030)  # the notch spans |y| < 10 mm; "beside" it: 10–30 mm from the middle


def _middle(profile: dict[float, float]) -> float:
    return profile[min(profile, key=abs)]


def _beside(profile: dict[float, float]) -> float:
    return min(f for y, f in profile.items() if BESIDE[0] <= abs(y) <= BESIDE[1])


@pytest.mark.parametrize("noise, seed", [("none", 0), ("paper", 1), ("paper", 2)])
def test_box_is_best_grasped_from_above_near_the_middle(grasp_profile, noise, seed):
    profile = grasp_profile("box", noise, seed)
    best_y = min(profile, key=profile.get)
    assert abs(best_y) <= 0.0071
    assert np.isfinite(profile[best_y])
    # and the score worsens towards the ends
    assert _middle(profile) < min(f for y, f in profile.items() if abs(y) > 0.02)


@pytest.mark.parametrize("noise, seed", [("none", 0), ("paper", 1), ("paper", 2)])
def test_notched_box_middle_is_worse_than_beside_the_notch(grasp_profile, noise, seed):
    profile = grasp_profile("notched-box", noise, seed)
    assert np.isfinite(_beside(profile))
    assert _middle(profile) > _beside(profile)
    plain = grasp_profile("box", noise, seed)
    assert _middle(profile) > _middle(plain)


@pytest.mark.parametrize("name", SHAPES)
def test_every_paper_shape_gets_a_grasp_standing_on_the_table(name):
    result = plan(make_shape(name, noise="paper", seed=5), table=0.0)
    assert result.grasps, result.reason
    best = result.grasps[0]
    assert np.isfinite(best.score)
    assert best.pose[2, 3] > 0.0  # above the table


def test_cylinders_are_grasped_by_the_column_not_the_disc():
    result = plan(make_shape("cylinders"), table=0.0)
    for g in result.grasps:
        assert np.hypot(*g.pose[:2, 3]) < 0.025  # on the Ø 40 mm column
        assert g.pose[2, 3] > 0.020  # above the disc
