"""What the emulated base is: its identity, limits and default accelerations (a Pioneer
3-DX as ARCOS reports it), and how its odometry drifts from its true motion."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotModel:
    """Units as on the wire: mm, mm/s, mm/s², deg/s, deg/s², 0.1 V."""

    name: str = "emulator"
    robot_class: str = "Pioneer"
    subclass: str = "p3dx"
    serial: str = "EMU-0001"
    dist_conv: float = 0.485  # mm per XPOS/YPOS unit
    axle_mm: float = 357.0  # wheel track (2 / DiffConvFactor)
    trans_vel_top: int = 2200
    rot_vel_top: int = 500
    trans_accel_top: int = 2000
    rot_accel_top: int = 500
    trans_vel_max: int = 1500  # defaults the client may change with SETV / SETRV
    rot_vel_max: int = 300
    trans_accel: int = 300
    trans_decel: int = 300
    rot_accel: int = 100
    rot_decel: int = 100
    battery_decivolts: int = 130
    battery_drain_per_s: float = 0.0005  # 0.1 V per second of motion
    firmware: str = "emu-arcos 1.0"


P3DX = RobotModel()
P3AT = RobotModel(
    subclass="p3at",
    dist_conv=0.465,
    axle_mm=400.0,
    trans_vel_top=1200,
    rot_vel_top=300,
    trans_vel_max=1200,
)
MODELS = {"p3dx": P3DX, "p3at": P3AT}


@dataclass(frozen=True)
class DriftModel:
    """Odometry error per unit of true motion. Systematic (drawn once per seed): scale of
    the distance (`scale_sigma`, fraction), scale of the turn (`turn_scale_sigma`), a
    heading bias per metre (`heading_bias_sigma`, rad/m). Random (per step): distance
    noise variance `dist_var` m²/m, heading noise variances `heading_var_per_m` rad²/m
    and `heading_var_per_rad` rad²/rad."""

    scale_sigma: float = 0.001
    turn_scale_sigma: float = 0.003
    heading_bias_sigma: float = 0.0005
    dist_var: float = 1.6e-5
    heading_var_per_m: float = 2.5e-5
    heading_var_per_rad: float = 4.0e-4


NO_DRIFT = DriftModel(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
