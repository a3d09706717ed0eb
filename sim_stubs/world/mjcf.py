"""The world as one MuJoCo model (MJCF text plus texture assets), built in code.

Bodies and joints (names are part of the module's interface, used by
:mod:`sim_stubs.world.physics`):

- ``floor`` (plane), ``table`` (top box and legs), each object a free body
  ``object:<name>`` with invisible convex collision parts and its textured mesh.
- ``base``: joints ``base_x``, ``base_y`` (slides along map x, y) and ``base_yaw`` (hinge
  about z) put base_link at the base emulator's true pose; body, wheels.
- the arm on the plate at ``ARM_MOUNT`` (plus ``mount_error``): hinges ``j1`` … ``j5``
  whose angles are the ROS joint angles (rad) of :mod:`sim_stubs.world.arm`; site
  ``tool`` is the grasp frame; camera ``wrist`` (at ``true_tool_from_camera``); the hand is
  the physics object set's (:func:`sim_stubs.physics.hand_mjcf`, named ``gripper``):
  slides ``gripper/finger1``, ``gripper/finger2`` (travel from open, m, coupled equal),
  force-limited position actuators ``gripper/close1``, ``close2``.
- camera ``view``: a free camera for pictures.

Robot joints are driven kinematically (their positions set every step); they carry a
large armature so that contacts barely move them within a step. Collision classes:
robot geoms collide with the table and the objects, never with each other or the floor.
"""

from __future__ import annotations

import math

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from sim_stubs.objects import ObjectMesh
from sim_stubs.physics.hand import hand_mjcf, hand_names  # noqa: F401 - re-exported
from sim_stubs.physics.mjcf import Mjcf
from sim_stubs.physics.parts import Part
from sim_stubs.textures import rich_texture, table_texture

from . import arm
from .config import BASE_SIZE, WHEEL_RADIUS, WHEEL_TRACK, WorldConfig

_OPENCV_TO_MUJOCO = np.diag([1.0, -1.0, -1.0])
TOOL_IN_LINK5 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Rotation of the tool frame in the wrist-roll link (link x = approach, y = closing axis)."""

ROBOT_ARMATURE = 100.0
"""kg·m² (or kg on slides): makes the kinematically driven robot joints stiff."""

# contype / conaffinity: table and objects 1/1, floor 0/1 (objects only), robot 2/1
_TABLE = 'contype="1" conaffinity="1"'
_FLOOR = 'contype="0" conaffinity="1"'
_OBJECT = 'contype="1" conaffinity="1"'
_ROBOT = 'contype="2" conaffinity="1"'
_VISUAL = 'contype="0" conaffinity="0"'


def _f(values: object) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.asarray(values, dtype=float).ravel())


def _quat(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rotation, dtype=float).ravel())
    return q


def _mesh_xml(name: str, mesh: ObjectMesh) -> str:
    return (f'<mesh name="{name}" vertex="{_f(mesh.vertices)}" '
            f'face="{" ".join(str(int(i)) for i in mesh.faces.ravel())}" '
            f'texcoord="{_f(mesh.uv)}" inertia="shell"/>')


def _png(image_rgb: NDArray[np.uint8]) -> bytes:
    return cv2.imencode(".png", image_rgb[..., ::-1])[1].tobytes()


def _table_xml(config: WorldConfig) -> str:
    t = config.table
    cx, cy, h = t.center
    sx, sy = t.size
    legs = []
    for i, (dx, dy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        lx, ly = dx * (sx / 2 - 0.04), dy * (sy / 2 - 0.04)
        half = (h - t.thickness) / 2
        legs.append(f'<geom name="table:leg{i}" type="box" size="0.02 0.02 {half:.6g}"'
                    f' pos="{lx:.6g} {ly:.6g} {half:.6g}" material="m_leg" {_TABLE}/>')
    return f"""
    <body name="table" pos="{cx:.9g} {cy:.9g} 0">
      <geom name="table:top" type="box" size="{sx / 2:.9g} {sy / 2:.9g} {t.thickness / 2:.9g}"
            pos="0 0 {h - t.thickness / 2:.9g}" material="m_leg" friction="0.8" {_TABLE}/>
      <geom name="table:face" type="mesh" mesh="table_face" pos="0 0 {h + 1e-4:.9g}"
            material="m_table" {_VISUAL}/>
      {"".join(legs)}
    </body>"""


def _part_xml(part: Part, name: str, attributes: str, mesh: str) -> str:
    shape = (f'type="mesh" mesh="{mesh}"' if part.kind == "hull"
             else f'type="{part.kind}" size="{_f(part.size)}"')
    return f'<geom name="{name}" {shape} pos="{_f(part.pos)}" quat="{_f(part.quat)}" {attributes}/>'


def _object_xml(config: WorldConfig) -> tuple[str, str]:
    """The object's free body and its mesh assets."""
    obj = config.world_object()
    x, y, yaw = config.placement()
    z = config.table.center[2]
    geoms, assets = [], []
    for i, part in enumerate(obj.parts):
        name = f"object:{obj.name}:part{i}"
        assets.append(part.asset_xml(name))
        geoms.append(_part_xml(part, name, f'density="{part.density:.9g}" group="3"'
                               f' rgba="0.2 0.8 0.2 0.3" friction="{obj.friction} 0.01 0.001"'
                               f' condim="4" {_OBJECT}', name))
        if obj.mesh is None:
            geoms.append(_part_xml(part, f"{name}:visual",
                                   f'mass="0" material="m_obj_parts" {_VISUAL}', name))
    if obj.mesh is not None:
        geoms.append(f'<geom name="object:{obj.name}:visual" type="mesh" mesh="object"'
                     f' material="m_obj" mass="0" {_VISUAL}/>')
        assets.append(_mesh_xml("object", obj.mesh))
    body = f"""
    <body name="object:{obj.name}" pos="{x:.9g} {y:.9g} {z + 1e-4:.9g}"
          quat="{math.cos(yaw / 2):.9g} 0 0 {math.sin(yaw / 2):.9g}">
      <freejoint name="object:{obj.name}"/>
      {"".join(geoms)}
    </body>"""
    return body, "".join(assets)


def _camera_xml(name: str, pose: NDArray[np.float64], config: WorldConfig) -> str:
    k = config.intrinsics
    quat = _quat(pose[:3, :3] @ _OPENCV_TO_MUJOCO)
    return (f'<camera name="{name}" pos="{_f(pose[:3, 3])}" quat="{_f(quat)}"'
            f' resolution="{k.width} {k.height}" sensorsize="{k.width} {k.height}"'
            f' focalpixel="{k.fx:.9g} {k.fy:.9g}"'
            f' principalpixel="{(k.width - 1) / 2 - k.cx:.9g} {(k.height - 1) / 2 - k.cy:.9g}"/>')


GRIPPER = "gripper"
"""Name of the physics hand inside the world (its geoms ``gripper/pad1`` …)."""


def _hand_xml(config: WorldConfig) -> tuple[str, Mjcf]:
    """The hand: the physics object set's force-limited two-finger hand (METHOD §6) as
    a child of the wrist-roll link, the tool site, the flange and the wrist camera."""
    h = config.hand
    gripper = hand_mjcf(h, name=GRIPPER, squeeze=config.squeeze, friction=config.pad_friction,
                        mocap=False, pos=(0.0, 0.0, 0.0))
    half_len = h.pad_length / 2
    flange = arm.FLANGE_TO_TOOL - half_len - h.palm_depth
    camera = config.true_tool_from_camera()
    tool_quat = _quat(TOOL_IN_LINK5)
    body = f"""
            <body name="hand" pos="{arm.TOOL_LENGTH:.9g} 0 0" quat="{_f(tool_quat)}"
                  gravcomp="1" childclass="robot">
              <site name="tool" size="0.004" rgba="1 0 0 1" group="4"/>
              <geom name="arm:flange" type="cylinder" size="0.025 {flange / 2:.9g}"
                    pos="0 0 {-(arm.FLANGE_TO_TOOL + half_len + h.palm_depth) / 2:.9g}"
                    mass="0.2" material="m_arm"/>
              <geom name="arm:camera" type="box" size="0.02 0.012 0.015"
                    pos="{_f(camera[:3, 3] - [0, 0, 0.012])}" mass="0.05"
                    material="m_finger" {_VISUAL}/>
              {_camera_xml("wrist", camera, config)}
              {gripper.body}
            </body>"""
    return body, gripper


def _arm_xml(config: WorldConfig, hand_body: str) -> str:
    lo, hi = arm.JOINT_LOWER, arm.JOINT_UPPER
    mount, yaw = config.true_mount()
    a = f'armature="{ROBOT_ARMATURE}" damping="0"'
    return f"""
      <body name="arm_plate" pos="{_f(mount)}" gravcomp="1"
            quat="{math.cos(yaw / 2):.9g} 0 0 {math.sin(yaw / 2):.9g}">
        <geom name="arm:plate" type="cylinder" size="0.075 0.01" pos="0 0 0.01" mass="0.5"
              material="m_arm" {_ROBOT}/>
        <body name="link1" gravcomp="1">
          <joint name="j1" type="hinge" axis="0 0 1" range="{lo[0]} {hi[0]}" {a}/>
          <geom name="arm:column" type="cylinder" size="0.06 {(arm.SHOULDER_HEIGHT - 0.06) / 2:.9g}"
                pos="0 0 {0.02 + (arm.SHOULDER_HEIGHT - 0.06) / 2:.9g}" mass="1.0"
                material="m_arm" {_ROBOT}/>
          <body name="link2" pos="0 0 {arm.SHOULDER_HEIGHT}" gravcomp="1">
            <joint name="j2" type="hinge" axis="0 -1 0" range="{lo[1]} {hi[1]}" {a}/>
            <geom name="arm:shoulder" type="cylinder" size="0.045 0.05"
                  quat="0.7071068 0.7071068 0 0"
                  mass="0.5" material="m_arm" {_ROBOT}/>
            <geom name="arm:upper" type="capsule" fromto="0.03 0 0 {arm.UPPER_ARM - 0.03:.9g} 0 0"
                  size="0.032" mass="0.6" material="m_arm" {_ROBOT}/>
            <body name="link3" pos="{arm.UPPER_ARM} 0 0" gravcomp="1">
              <joint name="j3" type="hinge" axis="0 -1 0" range="{lo[2]} {hi[2]}" {a}/>
              <geom name="arm:elbow" type="cylinder" size="0.04 0.04" quat="0.7071068 0.7071068 0 0"
                    mass="0.3" material="m_arm" {_ROBOT}/>
              <geom name="arm:forearm" type="capsule" fromto="0.03 0 0 {arm.FOREARM - 0.03:.9g} 0 0"
                    size="0.028" mass="0.4" material="m_arm" {_ROBOT}/>
              <body name="link4" pos="{arm.FOREARM} 0 0" gravcomp="1">
                <joint name="j4" type="hinge" axis="0 1 0" range="{lo[3]} {hi[3]}" {a}/>
                <geom name="arm:wrist" type="cylinder" size="0.035 0.035"
                      quat="0.7071068 0.7071068 0 0"
                      mass="0.3" material="m_arm" {_ROBOT}/>
                <body name="link5" gravcomp="1">
                  <joint name="j5" type="hinge" axis="-1 0 0" range="{lo[4]} {hi[4]}" {a}/>
                  <geom name="arm:roll" type="cylinder"
                        size="0.03 {(arm.WRIST_TO_FLANGE - 0.04) / 2:.9g}"
                        pos="{0.04 + (arm.WRIST_TO_FLANGE - 0.04) / 2:.9g} 0 0"
                        quat="0.7071068 0 0.7071068 0"
                        mass="0.3" material="m_arm" {_ROBOT}/>
                  {hand_body}
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>"""


def _base_xml(config: WorldConfig, hand_body: str) -> str:
    lx, ly, lz = BASE_SIZE
    a = f'armature="{ROBOT_ARMATURE * 10}" damping="0"'
    body_lo = WHEEL_RADIUS * 0.6
    wheels = "".join(
        f'<geom name="base:wheel{i}" type="cylinder" size="{WHEEL_RADIUS} 0.024"'
        f' pos="0 {s * WHEEL_TRACK / 2:.9g} {WHEEL_RADIUS}" quat="0.7071068 0.7071068 0 0"'
        f' material="m_wheel" {_VISUAL}/>' for i, s in ((0, 1), (1, -1)))
    return f"""
    <body name="base" gravcomp="1">
      <joint name="base_x" type="slide" axis="1 0 0" {a}/>
      <joint name="base_y" type="slide" axis="0 1 0" {a}/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" {a}/>
      <geom name="base:body" type="box"
            size="{lx / 2:.9g} {ly / 2 - 0.03:.9g} {(lz - body_lo) / 2:.9g}"
            pos="-0.03 0 {(lz + body_lo) / 2:.9g}" mass="9" material="m_base" {_ROBOT}/>
      {wheels}
      {_arm_xml(config, hand_body)}
    </body>"""


def build_mjcf(config: WorldConfig) -> tuple[str, dict[str, bytes]]:
    """The world's MJCF text and its assets (texture PNGs) for ``config``."""
    k = config.intrinsics
    n = config.texture_size
    texture = rich_texture(n, config.seed)
    assets = {"object.png": _png(texture), "table.png": _png(table_texture(n, config.seed + 1)),
              "cube.png": _png(rich_texture(n, config.seed + 7)[: (n // 4) * 3, : (n // 4) * 4])}
    object_body, object_assets = _object_xml(config)
    hand_body, gripper = _hand_xml(config)
    sx, sy = config.table.size
    face = ObjectMesh("table_face",
                      np.array([[-sx / 2, -sy / 2, 0], [sx / 2, -sy / 2, 0],
                                [-sx / 2, sy / 2, 0], [sx / 2, sy / 2, 0]], float),
                      np.array([[0, 1, 3], [0, 3, 2]]),
                      np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float))
    xml = f"""
<mujoco model="sim_world">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{config.timestep}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <default>
    <default class="robot"><geom {_ROBOT}/></default>
  </default>
  <visual>
    <global offwidth="{max(k.width, 1280)}" offheight="{max(k.height, 960)}"/>
    <headlight active="0"/>
    <quality shadowsize="0"/>
    <map znear="0.005" zfar="30"/>
  </visual>
  <asset>
    <texture name="t_obj" type="2d" file="object.png"/>
    <texture name="t_table" type="2d" file="table.png"/>
    <texture name="t_floor" type="2d" builtin="checker" rgb1="0.62 0.62 0.60" rgb2="0.52 0.52 0.50"
             width="256" height="256"/>
    <texture name="t_cube" type="cube" file="cube.png" gridsize="3 4" gridlayout=".U..LFRB.D.."/>
    <material name="m_obj" texture="t_obj" specular="0" shininess="0"/>
    <material name="m_obj_parts" texture="t_cube" specular="0" shininess="0"/>
    <material name="m_table" texture="t_table" specular="0" shininess="0"/>
    <material name="m_floor" texture="t_floor" texrepeat="8 8" specular="0"/>
    <material name="m_leg" rgba="0.45 0.33 0.22 1" specular="0"/>
    <material name="m_base" rgba="0.65 0.12 0.10 1"/>
    <material name="m_wheel" rgba="0.08 0.08 0.08 1"/>
    <material name="m_arm" rgba="0.62 0.66 0.72 1"/>
    <material name="m_finger" rgba="0.15 0.15 0.17 1"/>
    <material name="m_pad" rgba="0.25 0.35 0.55 1"/>
    {object_assets}
    {_mesh_xml("table_face", face)}
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.55 0.55 0.55"
           ambient="0.45 0.45 0.45" castshadow="false"/>
    <light directional="true" pos="0 0 3" dir="-0.4 -0.3 -1" diffuse="0.3 0.3 0.3"
           castshadow="false"/>
    <geom name="floor" type="plane" size="6 6 0.1" material="m_floor" {_FLOOR}/>
    {_table_xml(config)}
    {object_body}
    {_base_xml(config, hand_body)}
    <camera name="view" pos="0 0 3" fovy="45"/>
  </worldbody>
  <equality>{gripper.equality}</equality>
  <actuator>{gripper.actuator}</actuator>
  <contact>{gripper.contact}</contact>
</mujoco>"""
    return xml, assets


def build_model(config: WorldConfig) -> mujoco.MjModel:
    """The compiled MuJoCo model of ``config``."""
    xml, assets = build_mjcf(config)
    return mujoco.MjModel.from_xml_string(xml, assets)
