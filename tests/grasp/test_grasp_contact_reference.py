"""The contact term F1 of every candidate against a direct evaluation of its definition.

The planner finds each candidate's footprint through a pair table (the voxels near P1's
closing line) and reduces it with sparse, per-group operations (grasp.contact). This test
evaluates docs/method.md §3 from first principles instead: for a candidate (P1, x, θ, pad
offset o) every surface voxel is put in the candidate frame, the footprint is the voxels
inside the pad rectangle, and d1, d2, the contacts, the opposition test and the rejection
follow the definitions. Every candidate of the paper's models (with and without the table,
with and without the arm's plane) must agree with it exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from grasp.candidates import make_candidates
from grasp.config import PlannerConfig
from grasp.contact import Reject, finger1_tolerance, width_tolerance
from grasp.model import build_model
from grasp.shapes import make_shape

GRAVITY = np.array([0.0, 0.0, -1.0])
_TOL = 1e-7  # the footprint's edge tolerance (m), as in grasp.contact.footprint
_EPS = 1e-9


def reference_f1(centres, normals, p1, x, z0, y0, angle, offset, config):
    """(reject, f1, width, contacts, near) per candidate, straight from the definitions."""
    hand, delta = config.hand, config.contact_threshold
    q = centres[None, :, :] - centres[p1][:, None, :]  # C×V×3
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    d = np.einsum("cvk,ck->cv", q, x)
    a, b = np.einsum("cvk,ck->cv", q, z0), np.einsum("cvk,ck->cv", q, y0)
    along_y, along_z = b * c - a * s, a * c + b * s - offset[:, None]
    foot = ((np.abs(along_y) <= 0.5 * hand.pad_width + _TOL)
            & (np.abs(along_z) <= 0.5 * hand.pad_length + _TOL))
    d1 = np.where(foot, d, np.inf).min(axis=1)
    d2 = np.where(foot, d, -np.inf).max(axis=1)
    near = foot & (d <= d1[:, None] + delta)
    far = foot & (d > delta) & (d >= d2[:, None] - delta)
    contacts = near.sum(axis=1) + far.sum(axis=1)
    sums = np.einsum("cv,vk->ck", far.astype(float), normals)
    facing = (np.einsum("ck,ck->c", sums, x)
              > np.cos(config.opposition_angle) * np.linalg.norm(sums, axis=1))
    width = d2 - d1
    reject = np.full(len(p1), int(Reject.NONE))
    reject[~facing] = Reject.NOT_OPPOSED
    reject[width > hand.max_opening + width_tolerance(config) + _EPS] = Reject.TOO_WIDE
    reject[(width <= 2 * delta) | (far.sum(axis=1) == 0)] = Reject.NO_FAR_SIDE
    reject[d1 < -finger1_tolerance(x, config) - _EPS] = Reject.FINGER1_COLLIDES
    s0 = config.s0
    f1 = np.where(contacts >= s0, 1.0, np.exp(s0 / np.maximum(contacts, 1)))
    return reject, f1, width, contacts, d1


def _katana_plane():
    from grasp.entry import katana_reach

    return katana_reach((-0.2, 0.0, 0.2015, 0.0)).constraint


@pytest.mark.parametrize("name", ["box", "notched-box", "ellipsoid", "sphere", "cylinders"])
@pytest.mark.parametrize("table", [0.0, None])
@pytest.mark.parametrize("arm", [False, True])
def test_every_candidate_matches_the_definition(name, table, arm):
    config = PlannerConfig()
    model = build_model(make_shape(name), config, GRAVITY)
    centres, normals = model.surface_centres, model.surface_normals
    plane = _katana_plane() if arm else None
    frames, cand = make_candidates(centres, normals, GRAVITY, plane, config, table)
    # The arm's iteration marks candidates whose pads never settled as unreachable: those
    # keep the contact term of their last step, which the definition does not name.
    checked = np.flatnonzero(cand.reject != Reject.UNREACHABLE)
    assert checked.size > 0.5 * len(cand.frame)
    for lo in range(0, checked.size, 2000):
        idx = checked[lo:lo + 2000]
        f = cand.frame[idx]
        reject, f1, width, contacts, near = reference_f1(
            centres, normals, frames.p1[f], frames.x[f], frames.z0[f], frames.y0[f],
            cand.angle[idx], cand.offset[idx], config)
        np.testing.assert_array_equal(cand.reject[idx], reject)
        ok = reject == Reject.NONE
        np.testing.assert_array_equal(cand.contacts[idx][ok], contacts[ok])
        np.testing.assert_allclose(cand.f1[idx][ok], f1[ok], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cand.width[idx][ok], width[ok], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cand.near[idx][ok], near[ok], rtol=0, atol=1e-12)
        assert np.isinf(cand.f1[idx][~ok]).all()


# Recorded before the sparse contact term (commit dc9bde3), at the default 7 mm voxels on the
# table z = 0: candidate count, rejection counts and the best three grasps (F, width m,
# contacts S). First principles where they apply: the 30 mm box spans four voxel columns,
# so its pads close on centres 4 × 7 = 28 mm apart, and its centred grasp scores F = 2.
RECORDED = {
    "box": {"candidates": 12360, "rejected": {"too_wide": 6084, "not_opposed": 120,
                                               "hand_collides": 4363},
            "top": [[2.0, 0.028, 80], [2.0, 0.028, 70], [2.0, 0.028, 68]]},
    "notched-box": {"candidates": 12576,
                    "rejected": {"finger1_collides": 1236, "too_wide": 5700,
                                 "not_opposed": 92, "hand_collides": 4170},
                    "top": [[58.228889011, 0.028, 72], [58.228889011, 0.028, 66],
                            [58.228889011, 0.028, 58]]},
    "ellipsoid": {"candidates": 2184, "rejected": {"not_opposed": 5, "hand_collides": 1914},
                  "top": [[2.0, 0.030044755, 32], [2.0, 0.029840533, 32],
                          [2.0, 0.029840533, 32]]},
    "sphere": {"candidates": 2160, "rejected": {"hand_collides": 1946},
               "top": [[2.0, 0.028361869, 42], [2.0, 0.028361869, 42],
                       [2.0, 0.028361869, 42]]},
    "cylinders": {"candidates": 13680,
                  "rejected": {"finger1_collides": 4288, "too_wide": 6746,
                               "hand_collides": 1672},
                  "top": [[2.0, 0.044147114, 48], [2.0, 0.042397374, 48],
                          [2.0, 0.044161772, 48]]},
}


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_plan_matches_the_recorded_results(name):
    from grasp.planner import plan

    result = plan(make_shape(name), table=0.0)
    expected = RECORDED[name]
    assert result.candidates == expected["candidates"]
    assert {k: v for k, v in result.rejected.items() if v} == expected["rejected"]
    top = [[g.score, g.width, g.contacts] for g in result.grasps[:3]]
    for got, want in zip(top, expected["top"], strict=True):
        assert got[0] == pytest.approx(want[0], abs=1e-8)
        assert got[1] == pytest.approx(want[1], abs=1e-8)
        assert got[2] == want[2]
