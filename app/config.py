"""The daemon's configuration, from robot.toml (docs/app.md "Configuration";
app/robot.example.toml is a complete example). Lengths m, angles rad, times s."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from behaviors.geometry import xyz_yaw
from behaviors.settings import HOME, STAGE_TIMEOUTS, PickSettings
from hardware.katana.model import default_model, load_model
from hardware.nodekit.zenoh_config import SessionOptions, ZenohConfigError, check_endpoint


class ConfigError(ValueError):
    """A configuration value that cannot be used (names the key)."""


@dataclass(frozen=True, eq=False)
class DaemonConfig:
    """robot: the key chunk in robot/<robot>/...; zenoh: the session; tick_hz: the tree's
    tick rate; journal / log_file: paths (log_file None: stderr only); base / camera:
    whether the robot has them; workspace: (min xyz, max xyz) in map that targets and
    base goals must lie in; arm_reach: with no base, the farthest target from the arm's
    base axis (m); stale: s without a state sample after which a driver counts as hung;
    base_pose: the base's pose in map when there is no base (x, y, θ)."""

    robot: str = "robot1"
    zenoh: SessionOptions = field(default_factory=SessionOptions)
    tick_hz: float = 20.0
    journal: Path = Path("unseen-grasp-journal.sqlite")
    log_file: Path | None = None
    base: bool = False
    camera: bool = False
    workspace: tuple[tuple[float, ...], tuple[float, ...]] = ((-5.0, -5.0, 0.0), (5.0, 5.0, 1.5))
    arm_reach: float = 0.62
    stale: float = 1.0
    base_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    settings: PickSettings = field(default_factory=PickSettings)
    table: dict[str, list[float]] | None = None
    ui: dict[str, Any] = field(default_factory=dict)


def _get(d: dict[str, Any], key: str, kind: type | tuple[type, ...], default: Any,
         where: str) -> Any:
    v = d.get(key, default)
    if kind in (float, (int, float)) and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, kind) or isinstance(v, bool) and kind is not bool:
        raise ConfigError(f"{where}.{key} must be {getattr(kind, '__name__', kind)}, got {v!r}")
    if isinstance(v, float) and not math.isfinite(v):
        raise ConfigError(f"{where}.{key} must be finite")
    return v


def _vec(d: dict[str, Any], key: str, n: int, default: Any, where: str) -> tuple[float, ...]:
    v = d.get(key, default)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}.{key} must be {n} numbers") from None
    if a.shape != (n,) or not np.isfinite(a).all():
        raise ConfigError(f"{where}.{key} must be {n} finite numbers, got {v!r}")
    return tuple(float(x) for x in a)


def _matrix(d: dict[str, Any], key: str, default: np.ndarray, where: str) -> np.ndarray:
    if key not in d:
        return default
    try:
        a = np.asarray(d[key], dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}.{key} must be a 4×4 matrix") from None
    if a.shape != (4, 4) or not np.isfinite(a).all():
        raise ConfigError(f"{where}.{key} must be a finite 4×4 matrix")
    if not np.allclose(a[:3, :3].T @ a[:3, :3], np.eye(3), atol=1e-6) or \
            not np.allclose(a[3], [0, 0, 0, 1]):
        raise ConfigError(f"{where}.{key} must be a rigid transform")
    return a


def from_dict(raw: dict[str, Any], base_dir: Path = Path(".")) -> DaemonConfig:
    """Build and check a DaemonConfig from the parsed TOML tables."""
    known = {"robot", "zenoh", "daemon", "arm", "base", "camera", "pick", "workspace", "ui",
             "world"}
    unknown = set(raw) - known
    if unknown:
        raise ConfigError(f"unknown table(s) {', '.join(sorted(unknown))}; known: "
                          f"{', '.join(sorted(known))}")
    robot = raw.get("robot", {})
    name = _get(robot, "name", str, "robot1", "robot")
    if not name or any(c in name for c in "/*$?#"):
        raise ConfigError(f"robot.name {name!r} must be one non-empty key chunk")
    z = raw.get("zenoh", {})
    try:
        listen = tuple(check_endpoint(e) for e in _get(z, "listen", list, [], "zenoh"))
        connect = tuple(check_endpoint(e) for e in _get(z, "connect", list, [], "zenoh"))
    except ZenohConfigError as exc:
        raise ConfigError(f"zenoh: {exc}") from None
    zfile = z.get("config_file")
    zopts = SessionOptions(listen, connect, None if zfile is None else base_dir / zfile,
                           _get(z, "mode", str, "peer", "zenoh"),
                           _get(z, "multicast", bool, False, "zenoh"))
    dmn = raw.get("daemon", {})
    tick = _get(dmn, "tick_hz", (int, float), 20.0, "daemon")
    if not 10.0 <= tick <= 200.0:
        raise ConfigError(f"daemon.tick_hz must lie in [10, 200], got {tick}")
    log_file = dmn.get("log_file")
    arm = raw.get("arm", {})
    model = load_model(base_dir / arm["model"]) if "model" in arm else default_model()
    plate = xyz_yaw(_vec(arm, "mount", 4, (0.0, 0.0, 0.0, 0.0), "arm"))
    home = _vec(arm, "home", 5, HOME, "arm")
    try:
        model.check_joints(home)
    except ValueError as exc:
        raise ConfigError(f"arm.home: {exc}") from None
    base = raw.get("base", {})
    cam = raw.get("camera", {})
    pick = raw.get("pick", {})
    timeouts = dict(STAGE_TIMEOUTS)
    for k in pick.get("timeouts", {}):
        if k not in timeouts:
            raise ConfigError(f"pick.timeouts.{k}: unknown stage; one of {', '.join(timeouts)}")
        timeouts[k] = _get(pick["timeouts"], k, (int, float), 60.0, "pick.timeouts")
    table = pick.get("table")
    settings = PickSettings(
        arm_model=model, base_from_plate=plate,
        tool_from_camera=_matrix(cam, "tool_from_camera", PickSettings().tool_from_camera,
                                 "camera"),
        home=home,
        orbit_distance=_get(pick, "orbit_distance", (int, float), 0.30, "pick"),
        orbit_min_distance=_get(pick, "orbit_min_distance", (int, float), 0.12, "pick"),
        orbit_views_per_stance=_get(pick, "orbit_views_per_stance", int, 8, "pick"),
        orbit_stances=_vec(pick, "orbit_stances", len(pick.get("orbit_stances", [0.0, 0.6,
                           -0.6])), (0.0, 0.6, -0.6), "pick"),
        orbit_max_stances=_get(pick, "orbit_max_stances", int,
                               PickSettings().orbit_max_stances, "pick"),
        model_min_sectors=_get(pick, "model_min_sectors", int, 3, "pick"),
        min_views=_get(pick, "min_views", int, 8, "pick"),
        approach=_get(pick, "approach", (int, float), 0.08, "pick"),
        lift=_get(pick, "lift", (int, float), 0.10, "pick"),
        empty_fraction=_get(pick, "empty_fraction", (int, float), 0.03, "pick"),
        table=None if table is None else float(table),
        standoff=_get(pick, "standoff", (int, float), 0.45, "pick"),
        model_retries=_get(pick, "model_retries", int, 2, "pick"),
        grasp_retries=_get(pick, "grasp_retries", int, 2, "pick"),
        record_dir=None if "record_dir" not in pick else str(
            base_dir / _get(pick, "record_dir", str, None, "pick")),
        timeouts=timeouts,
    )
    ws = raw.get("workspace", {})
    world = raw.get("world", {})
    table = None
    if "table_center" in world or "table_size" in world:
        table = {"center": list(_vec(world, "table_center", 3, None, "world")),
                 "size": list(_vec(world, "table_size", 2, None, "world"))}
    if table is not None:
        from behaviors.work import TableSpec

        settings = replace(settings, table_footprint=TableSpec(
            tuple(table["center"]), tuple(table["size"])))
    ui = raw.get("ui", {})
    for key, kind in (("host", str), ("port", int), ("user", str), ("password", str),
                      ("router_auth", bool)):
        if key in ui:
            _get(ui, key, kind, None, "ui")
    return DaemonConfig(
        robot=name, zenoh=zopts, tick_hz=tick,
        journal=base_dir / _get(dmn, "journal", str, "unseen-grasp-journal.sqlite", "daemon"),
        log_file=None if log_file is None else base_dir / str(log_file),
        base=_get(base, "enabled", bool, False, "base"),
        camera=_get(cam, "enabled", bool, False, "camera"),
        workspace=(_vec(ws, "min", 3, (-5.0, -5.0, 0.0), "workspace"),
                   _vec(ws, "max", 3, (5.0, 5.0, 1.5), "workspace")),
        arm_reach=_get(arm, "reach", (int, float), 0.62, "arm"),
        stale=_get(dmn, "stale", (int, float), 1.0, "daemon"),
        base_pose=_vec(base, "pose", 3, (0.0, 0.0, 0.0), "base"),
        settings=settings, table=table, ui=dict(ui),
    )


def load(path: str | Path) -> DaemonConfig:
    """robot.toml → DaemonConfig (ConfigError names the file and the key)."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not TOML: {exc}") from None
    try:
        return from_dict(raw, p.parent)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
