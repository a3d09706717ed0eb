"""Parameters of the pick (frozen; the daemon builds them from robot.toml, docs/app.md).
Lengths m, angles rad, times s; poses 4×4."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hardware.katana.model import ArmModel, default_model

HOME = (0.0, 2.0, -1.9, -1.2, 0.0)  # rad: folded over the base, hand down, camera clear


def _eye() -> np.ndarray:
    return np.eye(4)


def _camera() -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (0.0, 0.045, -0.14)  # on the wrist, above the hand, behind the pads
    return t


STAGE_TIMEOUTS = {
    "orbit": 240.0, "model": 300.0, "plan": 120.0, "drive": 120.0, "correct": 240.0,
    "approach": 60.0, "grasp": 30.0, "lift": 30.0, "carry": 120.0, "place": 60.0,
    "home": 60.0,
}


@dataclass(frozen=True, eq=False)
class PickSettings:
    """Everything the pick tree reads besides the blackboard.

    base_from_plate: the arm's mounting plate in base_link. tool_from_camera: the camera
    in the tool frame (hand-eye calibration). home: arm joints at rest and while driving.
    each re-orbit multiplies the views by `more_views`. approach: the
    pre-grasp stand-off along the approach axis; lift: the lift height; empty_fraction:
    a closed gripper more closed than this (0 closed … 1 open) holds nothing. table: the
    support surface z in map (None: the lowest model point). standoff: how far from the
    target the base stops (m, when a base is present). orbit: from each stance (with a
    known table, up to `orbit_max_stances` chosen around it; else angles about the target
    from the first, rad; base only) `orbit_views_per_stance` views at
    `orbit_min_distance`…`orbit_distance` m from the target; the model must show sides
    facing `model_min_sectors` of 8 directions (an orbit from one side sees about 3).
    timeouts per stage (s)."""

    arm_model: ArmModel = field(default_factory=default_model)
    base_from_plate: np.ndarray = field(default_factory=_eye)
    tool_from_camera: np.ndarray = field(default_factory=_camera)
    home: tuple[float, ...] = HOME
    orbit_distance: float = 0.30
    orbit_min_distance: float = 0.12
    orbit_views_per_stance: int = 8
    orbit_stances: tuple[float, ...] = (0.0, 0.6, -0.6)
    # with a known table: stances around it (behaviors/orbit_plan); one by default: every
    # drive between stances turned the simulated base by degrees, and the stances' fits
    # did not bring their surfaces together reliably (docs/app.md "What runs today")
    orbit_max_stances: int = 1
    orbit_floor: float = 0.03  # m above the target that camera and tool point keep
    more_views: float = 1.5
    min_views: int = 8
    model_min_sectors: int = 3
    approach: float = 0.08
    lift: float = 0.10
    empty_fraction: float = 0.03
    table: float | None = None
    standoff: float = 0.45
    model_retries: int = 2
    grasp_retries: int = 2
    timeouts: dict[str, float] = field(default_factory=lambda: dict(STAGE_TIMEOUTS))
    planner_top: int = 10
    model_sigma: float = 0.003  # m, 1σ of the model's position in map (F3's model error)
    table_footprint: object = None  # behaviors.work.TableSpec of the known table, or None
    # wrist views for the re-correction after the drive, chosen as the orbit's views of one
    # stance (orbit_min_distance … orbit_distance): their own model placed the orbit's
    # stances, where the re-observation's close pattern was refused as not covered
    correct_views: int = 8
    correct_roi: float = 0.15  # m: object + base error
    # m: the pads' expected error along the closing axis after the drive, with a registered
    # view fit / without (about 1σ of the base's stop error after a 1–2 m drive along one
    # axis, docs/base.md "Drift"); a grasp whose width plus twice this exceeds the gripper's
    # full opening (arm_model.gripper.max_opening) is re-planned
    registered_residual: float = 0.003
    drive_residual: float = 0.005
    # the pose error (1σ, m and rad) the Correct stage's planar fit adds to the EKF's
    # covariance: after a drive around the table the simulated base was 14–27 mm and
    # 1–2.4° off its EKF pose, well beyond the EKF's own covariance
    prior_floor: float = 0.015
    prior_floor_angle: float = 0.035
    open_fraction: float = 0.9  # the gripper counts as fully open above this (0 … 1)
    camera_timeout: float = 5.0
    move_timeout: float = 30.0
    # a directory the model stage writes each orbit into (images, CAMERA.json, POSES.json
    # with the poses the robot believed, in the format `python -m perception model` reads),
    # so that a model the robot refused can be rebuilt and studied offline; None: nothing
    record_dir: str | None = None


def table_height(settings: PickSettings) -> float | None:
    """The table top's height in map (m): the known table's, else the configured one."""
    if settings.table_footprint is not None:
        return float(settings.table_footprint.center[2])
    return settings.table
