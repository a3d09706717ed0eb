"""Planner and hand parameters: one frozen configuration, defaults from docs/method.md §3 and §6.

Every length is in metres and every angle in radians, in code and in the TOML file alike.
A TOML file may set any subset::

    [planner]
    voxel_size = 0.007
    contact_threshold = 0.004
    rotation_step = 0.2617993877991494   # 15°

    [hand]
    max_opening = 0.05
    pad_length = 0.06

Unknown keys and out-of-range values raise :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration value or file is invalid; the message names the key."""


MIN_ROTATION_STEP = math.radians(1.0)
"""Finest approach rotation step (rad): 360 rotations per contact at most."""


def _check_number(key: str, value: Any, optional: bool = False) -> None:
    """A real number (bool is not one: TOML's ``true`` must not read as 1 m)."""
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key} must be a number, got {type(value).__name__} {value!r}")


@dataclass(frozen=True)
class HandGeometry:
    """The parallel two-finger hand of docs/method.md §6, in its grasp frame (§5).

    Each finger is a box ``finger_thickness`` (x) × ``pad_width`` (y) × ``pad_length`` (z)
    centred on its pad centre; the palm spans ``palm_width`` along x, ``pad_width`` along y
    and ``palm_depth`` along −z, starting where the fingers end (z = −pad_length/2).
    """

    pad_length: float = 0.060
    pad_width: float = 0.030
    finger_thickness: float = 0.010
    sponge_thickness: float = 0.004
    max_opening: float = 0.050
    palm_depth: float = 0.040
    approach_distance: float = 0.050
    approach_margin: float | None = None
    """Opening during the approach = planned width + this; None = fully open."""

    @property
    def palm_width(self) -> float:
        return self.max_opening + 2.0 * self.finger_thickness

    def approach_opening(self, width: float) -> float:
        if self.approach_margin is None:
            return self.max_opening
        return min(self.max_opening, width + self.approach_margin)


@dataclass(frozen=True)
class PlannerConfig:
    """Voxel model, scoring and search parameters (docs/method.md §2, §3)."""

    voxel_size: float = 0.007
    thinning_diameter: float = 0.005
    thinning_half_length: float = 0.015
    contact_threshold: float = 0.004
    s0_fraction: float = 0.3
    moment_gain: float = 10.0
    moment_threshold: float = 1.0
    opposition_angle: float = math.radians(30.0)
    rotation_step: float = math.radians(15.0)
    axis_gravity_tolerance: float = math.radians(5.0)
    dedupe_angle: float = math.radians(15.0)
    arm_axis_snap: float = math.radians(10.0)
    """With a 5-DOF arm: a closing axis this close to the normal of the arm's approach plane
    is turned onto it, so that the arm can approach it from every side."""
    w1: float = 1.0
    w2: float = 1.0
    w3: float = 1.0
    table_clearance: float = 0.0
    collision_margin: float | None = None
    """Clearance kept between hand parts and voxel centres; None = contact_threshold."""
    hand: HandGeometry = field(default_factory=HandGeometry)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name != "hand":
                _check_number(f"planner.{f.name}", getattr(self, f.name),
                              optional=f.name == "collision_margin")
        if not isinstance(self.hand, HandGeometry):
            raise ConfigError(f"hand must be a HandGeometry, got {type(self.hand).__name__}")
        for f in fields(HandGeometry):
            _check_number(f"hand.{f.name}", getattr(self.hand, f.name),
                          optional=f.name == "approach_margin")
        positive = (
            "voxel_size", "thinning_diameter", "thinning_half_length", "contact_threshold",
            "s0_fraction", "moment_gain", "rotation_step", "opposition_angle",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"planner.{name} must be a positive number, got {value!r}")
        for name in ("moment_threshold", "w1", "w2", "w3", "table_clearance",
                     "axis_gravity_tolerance", "dedupe_angle", "arm_axis_snap"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"planner.{name} must be a number ≥ 0, got {value!r}")
        if self.rotation_step > 2 * math.pi:
            raise ConfigError("planner.rotation_step must be at most 2π")
        if self.rotation_step < MIN_ROTATION_STEP:
            raise ConfigError(f"planner.rotation_step must be at least {MIN_ROTATION_STEP:.4g} rad "
                              f"(1°, {round(2 * math.pi / MIN_ROTATION_STEP)} rotations), "
                              f"got {self.rotation_step!r}")
        if self.opposition_angle >= math.pi / 2:
            raise ConfigError("planner.opposition_angle must be below π/2")
        if self.collision_margin is not None and not (
            math.isfinite(self.collision_margin) and self.collision_margin >= 0
        ):
            raise ConfigError("planner.collision_margin must be ≥ 0")
        for f in fields(HandGeometry):
            value = getattr(self.hand, f.name)
            if f.name == "approach_margin" and value is None:
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"hand.{f.name} must be a number ≥ 0, got {value!r}")
        for name in ("pad_length", "pad_width", "max_opening"):
            if getattr(self.hand, name) <= 0:
                raise ConfigError(f"hand.{name} must be positive")

    @property
    def s0(self) -> float:
        """Contact count that saturates F1: a fraction of two fully covered pads' voxels."""
        pad_area = self.hand.pad_length * self.hand.pad_width
        return self.s0_fraction * 2.0 * pad_area / self.voxel_size**2

    @property
    def margin(self) -> float:
        return self.contact_threshold if self.collision_margin is None else self.collision_margin

    @property
    def rotations(self) -> int:
        """Number of approach rotations about the contact normal covering 360°."""
        return max(1, int(round(2 * math.pi / self.rotation_step)))


def _section(cls: type, values: Any, where: str) -> dict[str, Any]:
    if not isinstance(values, dict):
        raise ConfigError(f"[{where}] must be a table of keys, got {type(values).__name__} "
                          f"{values!r}")
    known = {f.name for f in fields(cls)} - {"hand"}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) in [{where}]: {', '.join(unknown)}")
    return values


def load_config(path: str | os.PathLike[str] | None = None, **overrides: Any) -> PlannerConfig:
    """Defaults, updated from a TOML file (if given), then by keyword ``overrides``."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"planner", "hand"})
    if unknown:
        raise ConfigError(f"unknown section(s): {', '.join(unknown)}")
    try:
        hand = HandGeometry(**_section(HandGeometry, data.get("hand", {}), "hand"))
        planner = _section(PlannerConfig, data.get("planner", {}), "planner")
        config = PlannerConfig(hand=hand, **planner)
        return replace(config, **overrides) if overrides else config
    except TypeError as exc:
        raise ConfigError(str(exc)) from None
