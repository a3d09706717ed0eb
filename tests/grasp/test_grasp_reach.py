"""F3: the reach term (docs/method.md §3 F3) through the planner's protocol and with the Katana."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from grasp.cloud import OrientedCloud
from grasp.planner import plan
from grasp.reach import ApproachPlane, plane_angles
from hardware.katana.kinematics import inverse
from hardware.katana.reach import KatanaReach, base_pose

PAPER_BASE = (-0.200, 0.0, 0.2015, 0.0)  # the object 200 mm in front of the arm


class CostlyReach:
    """A reach term without a plane constraint and with a finite cost: prefers y > 10 mm."""

    constraint = None

    @staticmethod
    def cost(y):
        return np.where(y > 0.010, 0.0, 50.0)

    def evaluate(self, poses):
        return self.cost(poses[:, 1, 3])


def test_a_finite_reach_cost_reorders_and_best_first_stays_exact(box_cloud):
    lazy = plan(box_cloud, table=0.0, reach=CostlyReach(), top=8)
    full = plan(box_cloud, table=0.0, reach=CostlyReach(), top=8, exhaustive=True)
    assert [g.score for g in lazy.grasps] == pytest.approx([g.score for g in full.grasps])
    for g in lazy.grasps:
        assert g.score == pytest.approx(g.f1 + g.f2 + g.f3)
        assert g.f3 == CostlyReach.cost(g.pose[1, 3])
    plain = plan(box_cloud, table=0.0, top=1)
    assert plain.grasps[0].pose[1, 3] < 0.010 < lazy.grasps[0].pose[1, 3]


def test_plane_angles_put_the_approach_in_the_plane():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    from grasp.frames import reference_axes

    z0, y0 = reference_axes(x, np.array([0.0, 0, -1]))
    normal = rng.normal(size=(500, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    angles, specific = plane_angles(x, z0, y0, normal)
    assert specific.all()
    for k in range(2):
        z = np.cos(angles[:, k])[:, None] * z0 + np.sin(angles[:, k])[:, None] * y0
        assert np.abs(np.einsum("ij,ij->i", z, normal)).max() < 1e-12
        assert np.abs(np.einsum("ij,ij->i", z, x)).max() < 1e-12
    plane = ApproachPlane(np.zeros(3), np.array([0, 0, 1.0]))
    _, defined = plane.normals(np.array([[0.0, 0, 0.3], [0.2, 0, 0]]))
    assert defined.tolist() == [False, True]


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_katana_grasps_are_solved_by_its_inverse_kinematics(box_cloud, yaw):
    """The paper's setting (and the arm turned): grasps exist and each one is an exact IK
    solution with the approach in the arm's vertical plane."""
    c, s = np.cos(yaw), np.sin(yaw)
    base = (-0.2 * c, -0.2 * s, 0.2015, yaw)
    reach = KatanaReach(base_pose(*base))
    result = plan(box_cloud, table=0.0, reach=reach)
    assert result.grasps, result.reason
    base_from_cloud = np.linalg.inv(reach.cloud_from_base)
    for g in result.grasps:
        assert g.f3 == 0.0
        in_base = base_from_cloud @ g.pose
        q = inverse(in_base)
        assert q is not None
        origin, approach = in_base[:3, 3], in_base[:3, 2]
        n_v = np.array([-origin[1], origin[0], 0.0]) / np.hypot(origin[0], origin[1])
        assert abs(approach @ n_v) < 1e-6


def test_a_box_turned_across_the_arm_is_grasped_across_the_plane(box_cloud):
    """Closing axis normal to the arm's plane: every approach qualifies (the snapped case)."""
    turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    turned = OrientedCloud(box_cloud.points @ turn.T, box_cloud.normals @ turn.T)
    reach = KatanaReach(base_pose(*PAPER_BASE))
    result = plan(turned, table=0.0, reach=reach)
    assert result.grasps, result.reason
    assert abs(result.grasps[0].pose[1, 0]) > 0.99  # closing along y, across the arm's plane
    for g in result.grasps:
        assert inverse(np.linalg.inv(reach.cloud_from_base) @ g.pose) is not None


def test_reach_costs_at_most_what_it_saves(box_cloud):
    with_arm = plan(box_cloud, table=0.0, reach=KatanaReach(base_pose(*PAPER_BASE)))
    assert with_arm.candidates < plan(box_cloud, table=0.0).candidates  # 2 rotations, not 24


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "grasp", "plan", *args], capture_output=True,
                          text=True, timeout=120)


def test_arm_base_option(tmp_path, box_cloud):
    from grasp.ply import write_ply

    path = tmp_path / "box.ply"
    write_ply(path, box_cloud)
    ok = _cli(str(path), "--json", "--table=0", "--arm-base=-0.2,0,0.2015,0")
    assert ok.returncode == 0, ok.stderr
    grasps = json.loads(ok.stdout)["grasps"]
    assert grasps and all(g["F3"] == 0.0 for g in grasps)
    far = _cli(str(path), "--json", "--table=0", "--arm-base=-1.5,0,0.2015,0")
    assert far.returncode == 1
    out = json.loads(far.stdout)
    assert out["grasps"] == [] and "reach" in out["reason"]
    bad = _cli(str(path), "--arm-base=1,2,3")
    assert bad.returncode == 2 and "--arm-base" in bad.stderr
