"""Shared set-up of the F3 tests: the simulated table, the Katana on its base, the box."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from grasp.uncertainty import Stance  # noqa: E402


@pytest.fixture(scope="session")
def mount() -> np.ndarray:
    """The arm's base frame on the base: 0.13 m forward, shoulder 0.45 m above the floor."""
    from grasp.stance import BaseGeometry

    return BaseGeometry().base_from_arm


@pytest.fixture(scope="session")
def home() -> Stance:
    from hardware.katana.f3_bench import home_stance

    return home_stance()


@pytest.fixture(scope="session")
def box_model():
    """The box's true surface in map (on the table top, 0.12 m from the +y edge)."""
    from hardware.katana.f3_bench import _scene_objects

    return _scene_objects("box")
