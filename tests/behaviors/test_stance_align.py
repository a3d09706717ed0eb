"""The orbit's stances brought into one frame before fusion (behaviors.work.align_stances):
rendered views of a box (sim_stubs.camera, real pycolmap), split into three stances by
azimuth as the base's stances around a table split them, two of them with a planar base
error in the poses the robot believes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from behaviors.geometry import se2
from behaviors.work import align_stances

pytest.importorskip("mujoco")


def _labels(stance: np.ndarray) -> dict[int, str]:
    """How align_stances names each stance index: by the order the views show them."""
    order = list(dict.fromkeys(int(k) for k in stance))
    return {k: f"stance {order.index(k) + 1}" for k in order}


@pytest.fixture(scope="module")
def orbit():
    from sim_stubs.camera import capture_orbit

    return capture_orbit("box", views=24, rings=2)


def test_stances_with_base_errors_are_brought_back_into_one_frame(orbit):
    poses = np.array(orbit.true_poses)
    centre = poses[:, :3, 3].mean(axis=0)
    azimuth = np.arctan2(poses[:, 1, 3] - centre[1], poses[:, 0, 3] - centre[0])
    stance = np.digitize(azimuth, [-math.pi / 3, math.pi / 3])  # three sectors of 120°
    errors = {0: np.eye(4), 1: se2(0.02, -0.01, math.radians(2.0)),
              2: se2(-0.015, 0.02, math.radians(-1.5))}
    believed = np.stack([errors[int(k)] @ p for k, p in zip(stance, poses, strict=True)])
    target = np.array([0.0, 0.0, 0.03])
    said: list[str] = []
    out, keep = align_stances(orbit.images, orbit.names, orbit.intrinsics, believed,
                              stance.tolist(), tuple(target), 0.12, 0.0,
                              lambda _f, m: said.append(m))

    def apart(a: np.ndarray, b: np.ndarray) -> float:
        """m: how far stance b's frame puts the object from where stance a's puts it."""
        rest = a @ np.linalg.inv(b)
        return float(np.linalg.norm((rest @ np.append(target, 1.0))[:3] - target))

    # every stance the step says it aligned is nearer the others than before (22–40 mm
    # of relative error; surface fits of partial models leave 4–13 mm); a stance it
    # could not align is left out of the model, never moved by a fit it does not trust
    first = {k: int(np.flatnonzero(stance == k)[0]) for k in range(3)}
    label = _labels(stance)
    aligned = [k for k in range(3) if any(m.startswith(f"{label[k]} aligned") for m in said)]
    assert aligned, said
    kept = [k for k in range(3) if keep[first[k]]]
    for k in range(3):
        if k not in kept:
            assert k not in aligned
    for a in kept:
        for b in aligned:
            if a == b:
                continue
            i, j = first[a], first[b]
            before = apart(believed[i] @ np.linalg.inv(poses[i]),
                           believed[j] @ np.linalg.inv(poses[j]))
            after = apart(out[i] @ np.linalg.inv(poses[i]), out[j] @ np.linalg.inv(poses[j]))
            assert after < 0.6 * before, (a, b, before, after, said)


def test_a_stance_that_cannot_be_aligned_is_left_out(orbit):
    poses = np.array(orbit.true_poses)
    centre = poses[:, :3, 3].mean(axis=0)
    azimuth = np.arctan2(poses[:, 1, 3] - centre[1], poses[:, 0, 3] - centre[0])
    stance = np.digitize(azimuth, [-math.pi / 3, math.pi / 3])
    believed = poses.copy()
    far = stance == 2
    believed[far] = se2(0.0, 0.0, math.radians(40.0)) @ poses[far]  # no drift does this
    said: list[str] = []
    out, keep = align_stances(orbit.images, orbit.names, orbit.intrinsics, believed,
                              stance.tolist(), (0.0, 0.0, 0.03), 0.12, 0.0,
                              lambda _f, m: said.append(m))
    # the turned stance is never moved by a fit: left out, or kept as it was
    assert not any(m.startswith(f"{_labels(stance)[2]} aligned") for m in said), said
    assert not keep[far].any() or np.allclose(out[far], believed[far]), said
