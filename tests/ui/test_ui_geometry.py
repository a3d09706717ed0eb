"""The tablet's tap → table point geometry (app/ui/geometry.py) on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from app.ui.geometry import NotOnTable, Pinhole, pixel_to_table

CAM = Pinhole(640, 480, 500.0, 500.0, 319.5, 239.5)


def looking_down(height: float, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """Camera at (x, y, height) in map, optical axis straight down, image x along map +x."""
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = (x, y, height)
    return T


def test_centre_pixel_lands_below_the_camera() -> None:
    p = pixel_to_table(CAM, looking_down(1.5, 0.3, -0.2), 319.5, 239.5, table_z=0.7)
    np.testing.assert_allclose(p, [0.3, -0.2, 0.7], atol=1e-12)


def test_offset_pixel_scales_with_depth() -> None:
    # 100 px right of centre at 0.8 m depth with f = 500 px: 0.16 m along map +x;
    # 50 px down (image y) is map −y for this camera.
    p = pixel_to_table(CAM, looking_down(1.5), 419.5, 289.5, table_z=0.7)
    np.testing.assert_allclose(p, [0.16, -0.08, 0.7], atol=1e-12)


def test_ray_that_misses_the_table_is_refused() -> None:
    up = looking_down(1.5)
    up[:3, :3] = np.diag([1.0, 1.0, 1.0])  # optical axis up
    with pytest.raises(NotOnTable, match="does not point down"):
        pixel_to_table(CAM, up, 319.5, 239.5, table_z=0.7)


def test_table_above_the_camera_is_refused() -> None:
    with pytest.raises(NotOnTable, match="behind the camera"):
        pixel_to_table(CAM, looking_down(0.5), 319.5, 239.5, table_z=0.7)


def test_pixel_outside_the_image_is_refused() -> None:
    with pytest.raises(NotOnTable, match="outside the 640×480 image"):
        pixel_to_table(CAM, looking_down(1.5), 700.0, 10.0, table_z=0.7)
