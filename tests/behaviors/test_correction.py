"""The Correct stage's geometry, pure (docs/app.md "Correct", "Drives"): the planar fit
of a one-sided partial cloud with the EKF's prior, the error along the pads' line, the
base body's clearance from its size, and the place turned about the vertical."""

from __future__ import annotations

import math

import numpy as np
import pytest

from behaviors.geometry import se2, turned_about
from behaviors.work import (
    BASE_SWEEP,
    TableSpec,
    along,
    drive_clear,
    object_prior,
    planar_fit,
)


def _box(centre, size=(0.03, 0.12, 0.06), spacing=0.002, faces="all"):
    """Oriented points on a box's top and sides (map, m), `faces` "all" or "front"
    (the top and the −x face only: what the arm sees from its side)."""
    cx, cy, z0 = centre
    sx, sy, sz = (s / 2 for s in size)
    pts, nrm = [], []
    u = np.arange(-1.0, 1.0 + 1e-9, spacing / max(sx, sy, sz))

    def face(fn, n):
        for a in u:
            for b in u:
                p = fn(a, b)
                if p is not None:
                    pts.append(p)
                    nrm.append(n)

    face(lambda a, b: (cx + a * sx, cy + b * sy, z0 + 2 * sz), (0, 0, 1))
    face(lambda a, b: (cx - sx, cy + a * sy, z0 + sz + b * sz), (-1, 0, 0))
    if faces == "all":
        face(lambda a, b: (cx + sx, cy + a * sy, z0 + sz + b * sz), (1, 0, 0))
        face(lambda a, b: (cx + a * sx, cy - sy, z0 + sz + b * sz), (0, -1, 0))
        face(lambda a, b: (cx + a * sx, cy + sy, z0 + sz + b * sz), (0, 1, 0))
    p, n = np.unique(np.round(np.array(pts), 6), axis=0, return_index=True)
    return p, np.array(nrm, float)[n]


def _moved(points, t):
    return points @ t[:3, :3].T + t[:3, 3]


CENTRE = (0.9, -0.1, 0.40)
BASE = (0.35, -0.1, 0.0)
PRIOR = object_prior(np.diag([0.015 ** 2, 0.015 ** 2, 0.035 ** 2]), BASE, CENTRE)


def test_a_fully_seen_box_gives_the_whole_planar_error():
    model, normals = _box(CENTRE)
    error = se2(0.012, -0.02, math.radians(1.5))  # the believed map → the model's map
    seen = _moved(model, np.linalg.inv(error))
    fit = planar_fit(seen, model, normals, PRIOR, seen.mean(axis=0))
    c = np.append(np.asarray(CENTRE), 1.0)
    assert np.linalg.norm((fit.transform @ np.linalg.inv(error) @ c)[:3] - c[:3]) < 0.001
    assert fit.fitness > 0.95 and fit.rmse < 0.0005


def test_a_one_sided_view_corrects_what_it_pins_and_keeps_the_prior_elsewhere():
    model, normals = _box(CENTRE)
    front, _ = _box(CENTRE, faces="front")  # the top and the face towards the arm
    error = se2(0.015, 0.02, 0.0)
    fit = planar_fit(_moved(front, np.linalg.inv(error)), model, normals, PRIOR,
                     front.mean(axis=0))
    # x (across the face seen) is pinned by the data …
    assert abs(fit.transform[0, 3] - 0.015) < 0.001
    assert along(fit.covariance, fit.centre, CENTRE, (1, 0, 0)) < 0.001
    # … y (along the face) is the top's edges' business: pinned by its ends, not better
    # known than the data allow — the covariance must not claim what the fit missed
    miss = abs(fit.transform[1, 3] - 0.02)
    assert miss < 0.001 or miss < 3 * along(fit.covariance, fit.centre, CENTRE, (0, 1, 0))


def test_the_object_prior_grows_with_the_lever_of_the_heading_error():
    near = object_prior(np.diag([1e-10, 1e-10, 0.01 ** 2]), (0.6, 0.0, 0.0), (0.9, 0.0, 0.4))
    far = object_prior(np.diag([1e-10, 1e-10, 0.01 ** 2]), (0.3, 0.0, 0.0), (0.9, 0.0, 0.4))
    # a heading error moves the object sideways (y) by θ · distance
    assert math.sqrt(near[2, 2]) == pytest.approx(0.003, rel=0.05)
    assert math.sqrt(far[2, 2]) == pytest.approx(0.006, rel=0.05)
    assert math.sqrt(far[1, 1]) < 1e-4  # not along the line of sight


def test_the_drive_clearance_is_the_base_body_turning():
    assert BASE_SWEEP == pytest.approx(math.hypot(0.2275 + 0.03, 0.1605), abs=1e-9)
    table = TableSpec((1.0, 0.0, 0.40), (0.6, 0.8))
    # a stop pose 0.33 m off the table's edge (grasp.stance's disc and clearance): clear
    assert drive_clear((0.0, 0.0, 0.0), (0.37, 0.0, 0.0), table)
    # ending 0.30 m off the edge: the turning body's corner would meet a leg
    assert not drive_clear((0.0, 0.0, 0.0), (0.40, 0.0, 0.0), table)
    # passing the table's side 0.25 m off it is clear (the body's half width + margin) …
    assert drive_clear((0.3, -0.65, 0.0), (1.7, -0.65, 0.0), table)
    # … 0.18 m off it is not
    assert not drive_clear((0.3, -0.58, 0.0), (1.7, -0.58, 0.0), table)


def test_a_pose_turned_about_the_object_keeps_its_distance_and_turns_its_approach():
    pose = np.eye(4)
    pose[:3, 3] = (0.9, -0.15, 0.45)
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # approach along +x
    out = turned_about(pose, (0.9, -0.1, 0.43), math.pi / 2)
    np.testing.assert_allclose(out[:3, 3], (0.95, -0.1, 0.45), atol=1e-12)
    np.testing.assert_allclose(out[:3, 2], (0.0, 1.0, 0.0), atol=1e-12)


def test_the_width_checked_is_the_model_between_the_pads_not_the_voxel_count():
    from behaviors.stages import grasp_span
    from hardware.katana.model import default_model

    model, normals = _box(CENTRE)  # 30 mm along x
    pose = np.eye(4)
    pose[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # closing along x, approach along −y
    pose[:3, 3] = (CENTRE[0], CENTRE[1] - 0.03, CENTRE[2] + 0.03)
    gripper = default_model().gripper
    assert grasp_span(pose, (model, normals), gripper, 0.037) == pytest.approx(0.030, abs=0.001)
    assert grasp_span(pose, None, gripper, 0.037) == 0.037  # no model: the planned width


def _back(centre, size=(0.03, 0.12, 0.06), spacing=0.002):
    """The +x face and the ends of the box: what a stance across the table sees."""
    model, normals = _box(centre, size, spacing)
    keep = (normals[:, 0] > 0.5) | (np.abs(normals[:, 1]) > 0.5)
    return model[keep], normals[keep]


def test_with_normals_a_thin_box_far_face_does_not_snap_onto_its_near_face():
    model, normals = _box(CENTRE, faces="front")  # near face and top: the placed stances
    far, far_n = _back(CENTRE)
    error = se2(0.01, 0.0, 0.0)  # the far stance believes the box 10 mm nearer its side
    seen = _moved(far, np.linalg.inv(error))  # its far face now 20 mm from the near face
    prior = np.diag(np.square([math.radians(4.0), 0.05, 0.05]))
    fit = planar_fit(seen, model, normals, prior, CENTRE, observed_normals=far_n)
    # no common face pins x: the fit leaves it at the prior and says so
    assert abs(fit.transform[0, 3]) < 0.003
    assert along(fit.covariance, fit.centre, CENTRE, (1, 0, 0)) > 0.02
    # without the normals the far face is pulled onto the near face's plane
    blind = planar_fit(seen, model, normals, prior, CENTRE)
    assert blind.transform[0, 3] < -0.01


def test_a_fit_stays_within_three_sigma_of_its_prior():
    model, normals = _box(CENTRE)
    seen = _moved(model, np.linalg.inv(se2(0.0, 0.0, math.radians(30.0))))
    prior = np.diag(np.square([math.radians(2.0), 0.01, 0.01]))
    fit = planar_fit(seen, model, normals, prior, CENTRE)
    assert abs(math.atan2(fit.transform[1, 0], fit.transform[0, 0])) <= math.radians(6.0) + 1e-9


def test_a_fit_of_the_object_measures_the_base_where_it_pins_and_not_elsewhere():
    from behaviors.work import FIT_INFLATION, FIX_FLOOR, base_fix_covariance

    floor = np.diag(np.square(FIX_FLOOR))
    assert np.allclose(base_fix_covariance(None, (0.3, 0.0, 0.0), CENTRE), floor)
    # an unpinned turn about the object (σ 2°) seen from 0.6 m: the base may swing 21 mm
    # sideways with it, and its heading is as unknown as the turn
    fit = np.diag([math.radians(2.0) ** 2, 1e-8, 1e-8])
    cov = base_fix_covariance(fit, (0.3, -0.1, 0.0), (0.9, -0.1, 0.4))
    assert cov[1, 1] == pytest.approx(FIT_INFLATION * (0.6 * math.radians(2.0)) ** 2
                                      + 1e-8 * FIT_INFLATION + FIX_FLOOR[1] ** 2)
    assert cov[2, 2] == pytest.approx(FIT_INFLATION * math.radians(2.0) ** 2
                                      + FIX_FLOOR[2] ** 2)
    assert cov[0, 0] == pytest.approx(FIT_INFLATION * 1e-8 + FIX_FLOOR[0] ** 2)


def test_a_stop_pose_keeps_its_own_grasp_when_reached_with_its_pre_grasp_and_lift():
    from types import SimpleNamespace

    from behaviors.work import _option_grasp
    from grasp.stance import TableTop

    pitch = math.radians(30.0)
    approach = np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    closing = np.array([0.0, 1.0, 0.0])
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = closing, np.cross(approach, closing), approach
    pose[:3, 3] = (0.45, 0.0, 0.0)  # in the arm's frame: 45 cm out at the shoulder's height
    arm = se2(0.2, -0.1, 0.3) @ np.diag([1.0, 1.0, 1.0, 1.0])
    arm[2, 3] = 0.45
    option = SimpleNamespace(pose=arm @ pose, score=1.5)
    grasp = SimpleNamespace(width=0.03)
    far = TableTop((5.0, 5.0), (0.6, 0.8), 0.0, 0.4)  # a table nowhere near
    got = _option_grasp(option, grasp, arm, far, [], 0.08, 0.1)
    assert got is not None and got.width == 0.03 and got.score == 1.5
    assert len(got.joints) == 5 and np.allclose(got.pose, arm @ pose)
    # excluded, or out of reach (the arm 40 cm farther back), it is not kept
    assert _option_grasp(option, grasp, arm, far, [arm @ pose], 0.08, 0.1) is None
    back = se2(0.2 - 0.4 * math.cos(0.3), -0.1 - 0.4 * math.sin(0.3), 0.3)
    back[2, 3] = 0.45
    assert _option_grasp(option, grasp, back, far, [], 0.08, 0.1) is None


@pytest.mark.parametrize("taken", [0.0, 0.6, 1.0])
def test_the_fix_left_once_the_ekf_took_part_of_the_fit_keeps_the_grasp_on_the_base(taken):
    """Correct gives its fit to the EKF; whatever share the EKF takes, the grasp moved
    by the remaining fix stands where the fit put it relative to the base (the arm then
    reaches it from the pose the EKF holds)."""
    from behaviors.geometry import planar_pose, remaining_fix

    here = (0.95, -0.74, 1.57)
    fit = se2(0.012, -0.031, math.radians(1.5))  # believed map → model's map
    measured = planar_pose(fit @ se2(*here))
    now = tuple(h + taken * (m - h) for h, m in zip(here, measured, strict=True))
    grasp = np.eye(4)
    grasp[:3, 3] = (0.87, -0.115, 0.45)  # in the model's map
    fix = remaining_fix(fit, here, now)
    in_base = np.linalg.inv(se2(*now)) @ np.linalg.inv(fix) @ grasp
    assert np.allclose(in_base, np.linalg.inv(se2(*measured)) @ grasp, atol=1e-12)
    if taken == 0.0:
        assert np.allclose(fix, fit, atol=1e-12)
    if taken == 1.0:
        assert np.allclose(fix, np.eye(4), atol=1e-12)
