"""Orbit geometry: spacing, cameras looking at the target, OpenCV axes, reachability."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perception.geometry import InputError
from perception.orbit import (
    MAX_NEIGHBOUR_ANGLE,
    Ring,
    default_rings,
    neighbour_angles,
    orbit_poses,
    views_for_spacing,
)

TARGET = np.array([0.4, -0.1, 0.05])


def _view_graph_connected(poses: np.ndarray, target: np.ndarray, max_angle: float) -> bool:
    d = poses[:, :3, 3] - target
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    near = np.arccos(np.clip(d @ d.T, -1, 1)) <= max_angle + 1e-9
    seen, frontier = {0}, [0]
    while frontier:
        i = frontier.pop()
        for j in np.nonzero(near[i])[0]:
            if int(j) not in seen:
                seen.add(int(j))
                frontier.append(int(j))
    return len(seen) == len(poses)


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.2, 1.4), st.floats(0.1, 0.6))
def test_one_ring_with_automatic_count_keeps_neighbours_within_20_degrees(elev, dist):
    poses = orbit_poses(TARGET, [Ring(elev, dist)])
    assert len(poses) == views_for_spacing(elev)
    assert neighbour_angles(poses, TARGET).max() <= MAX_NEIGHBOUR_ANGLE + 1e-9
    assert _view_graph_connected(poses, TARGET, MAX_NEIGHBOUR_ANGLE)


def test_default_two_rings_are_connected_within_20_degrees():
    poses = orbit_poses(TARGET, default_rings(0.3, 2, 18))
    assert len(poses) == 36
    assert neighbour_angles(poses, TARGET).max() <= MAX_NEIGHBOUR_ANGLE
    assert _view_graph_connected(poses, TARGET, MAX_NEIGHBOUR_ANGLE)


def test_cameras_look_at_the_target_with_opencv_axes_and_level_x():
    poses = orbit_poses(TARGET, default_rings(0.3, 2))
    for pose in poses:
        r = pose[:3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1)
        to_target = TARGET - pose[:3, 3]
        assert np.isclose(np.linalg.norm(to_target), 0.3)
        # z forward: the target is on the optical axis
        assert np.allclose(np.cross(r[:, 2], to_target / np.linalg.norm(to_target)), 0, atol=1e-12)
        assert r[:, 2] @ to_target > 0
        assert abs(r[2, 0]) < 1e-12  # image x horizontal
        assert r[2, 1] < 0  # image y points down in the world


def test_reachability_filter_drops_rejected_poses_and_checks_its_shape():
    rings = default_rings(0.3, 2, 18)
    everything = orbit_poses(TARGET, rings)
    seen_shape = []

    def front_half(poses: np.ndarray) -> np.ndarray:
        seen_shape.append(poses.shape)
        return poses[:, 0, 3] < TARGET[0]

    kept = orbit_poses(TARGET, rings, front_half)
    assert seen_shape == [(36, 4, 4)]
    assert np.array_equal(kept, everything[everything[:, 0, 3] < TARGET[0]])
    assert 0 < len(kept) < len(everything)
    with pytest.raises(InputError, match="shape"):
        orbit_poses(TARGET, rings, lambda p: np.ones(3, bool))


def test_bad_rings_and_targets_are_rejected():
    with pytest.raises(InputError):
        Ring(np.pi / 2, 0.3)
    with pytest.raises(InputError):
        Ring(0.3, -0.1)
    with pytest.raises(InputError):
        orbit_poses([0, 0, np.nan], [Ring(0.3, 0.3)])
    with pytest.raises(InputError):
        orbit_poses(TARGET, [])
