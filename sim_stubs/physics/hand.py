"""The two-finger hand of docs/method.md §6 as MuJoCo bodies: palm, two fingers with
sponge pads, force-limited closing (docs/method.md, "The hand").

The hand's body frame is the grasp frame of docs/method.md: origin midway between the pad
centres, x the closing axis (finger 1 at −x, finger 2 at +x), z the approach (palm →
fingertips), y = z × x. Each finger is a slide joint along x (``<name>/finger1``,
``<name>/finger2``): 0 = fully open (pad faces ``max_opening`` apart), ``max_opening``/2 =
closed to the middle; an equality keeps them equal (one motor, a symmetric linkage).
Each is driven by a position actuator (``<name>/close1``,
``<name>/close2``) whose force is limited to ``squeeze`` newtons, so that a finger closed
on an object presses it with exactly that force: the gripper's force limit.

Geometry from :class:`grasp.config.HandGeometry` (the planner's own hand model): a finger
is a box ``finger_thickness`` (x, the last ``sponge_thickness`` of it a soft pad) ×
``pad_width`` (y) × ``pad_length`` (z); the palm spans ``palm_width`` × ``pad_width`` ×
``palm_depth`` behind the fingers (z from −pad_length/2 − palm_depth to −pad_length/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from grasp.config import HandGeometry
from sim_stubs.physics.mjcf import Mjcf

CLOSING_SPEED = 0.08
"""The fingers' free closing speed (m/s) at the force limit: joint damping = squeeze / this."""
SPONGE_SOLREF = "0.01 1"
"""Pad contact: a stiff-ish spring (10 ms time constant, critically damped) — the sponge."""
SPONGE_SOLIMP = "0.9 0.97 0.004 0.5 2"
"""Impedance rising over the sponge's 4 mm."""


@dataclass(frozen=True)
class HandNames:
    """Names of the hand's MuJoCo elements (for ``mj_name2id``)."""

    body: str
    target: str
    """The mocap body that the hand is welded to (when built with ``mocap=True``)."""
    palm: str
    fingers: tuple[str, str]
    pads: tuple[str, str]
    joints: tuple[str, str]
    actuators: tuple[str, str]

    @property
    def geoms(self) -> tuple[str, ...]:
        return (self.palm, *self.fingers, *self.pads)


def hand_names(name: str = "hand") -> HandNames:
    return HandNames(
        body=name, target=f"{name}/target", palm=f"{name}/palm",
        fingers=(f"{name}/finger1", f"{name}/finger2"),
        pads=(f"{name}/pad1", f"{name}/pad2"), joints=(f"{name}/finger1", f"{name}/finger2"),
        actuators=(f"{name}/close1", f"{name}/close2"),
    )


def _f(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


def hand_mjcf(hand: HandGeometry | None = None, *, name: str = "hand", squeeze: float = 25.0,
              friction: float = 0.8, mocap: bool = True, pos: ArrayLike = (0.0, 0.0, 1.0),
              quat: ArrayLike = (1.0, 0.0, 0.0, 0.0), finger_mass: float = 0.03,
              palm_mass: float = 0.3) -> Mjcf:
    """The hand as MJCF pieces (body, actuators, equality, contact excludes).

    ``squeeze``: force limit per finger (N). ``friction``: the pads' sliding friction (µ;
    MuJoCo takes the larger of two touching geoms'). ``mocap``: the hand is a free body
    welded to a mocap body ``<name>/target`` (move the target by setting
    ``data.mocap_pos``/``mocap_quat``; the hand follows with real velocities); with
    ``mocap=False`` the body is a plain child for the caller to attach (e.g. under an arm's
    last link: paste ``body`` inside that link's body). ``pos``/``quat`` (w, x, y, z): the
    initial pose of the hand frame.
    """
    hand = hand or HandGeometry()
    n = hand_names(name)
    hl, hw, t = hand.pad_length / 2, hand.pad_width / 2, hand.finger_thickness
    sponge = min(hand.sponge_thickness, 0.9 * t)
    rigid = t - sponge
    half_open = hand.max_opening / 2
    depth = max(hand.palm_depth, 1e-3)
    pad_contact = (f'friction="{friction:g} {0.004 * friction:g} 0.0001" condim="4" '
                   f'solref="{SPONGE_SOLREF}" solimp="{SPONGE_SOLIMP}"')
    frame = f'friction="{friction:g} 0.002 0.0001" condim="4"'
    # closing at most CLOSING_SPEED when free: a finger that crosses a thin wall within one
    # step would pass through it (the gripper's motor is that slow anyway)
    damping = max(1.0, squeeze / CLOSING_SPEED)
    fingers = []
    for k, side in ((1, -1.0), (2, 1.0)):
        # joint axis points inwards: positive travel closes
        fingers.append(f"""
    <body name="{n.fingers[k - 1]}" pos="0 0 0" gravcomp="1">
      <joint name="{n.joints[k - 1]}" type="slide" axis="{-side:g} 0 0" range="0 {half_open:.6g}"
             damping="{damping:.6g}" armature="0.01"/>
      <geom name="{n.fingers[k - 1]}" type="box" size="{_f([rigid / 2, hw, hl])}"
            pos="{_f([side * (half_open + sponge + rigid / 2), 0, 0])}" mass="{finger_mass:g}"
            {frame} rgba="0.3 0.3 0.35 1"/>
      <geom name="{n.pads[k - 1]}" type="box" size="{_f([sponge / 2, hw, hl])}"
            pos="{_f([side * (half_open + sponge / 2), 0, 0])}" mass="0.002"
            {pad_contact} rgba="0.2 0.6 0.3 1"/>
    </body>""")
    inner = f"""
    <geom name="{n.palm}" type="box" size="{_f([hand.palm_width / 2, hw, depth / 2])}"
          pos="{_f([0, 0, -hl - depth / 2])}" mass="{palm_mass:g}" {frame} rgba="0.4 0.4 0.45 1"/>
    {''.join(fingers)}"""
    # one motor and a symmetric linkage: the fingers move together (the object cannot
    # slide with both fingers along x when the hand is shaken)
    equality = (f'<joint joint1="{n.joints[0]}" joint2="{n.joints[1]}" polycoef="0 1 0 0 0" '
                f'solref="0.004 1"/>')
    if mocap:
        # A mocap body moves by teleporting, which friction (a velocity constraint) does not
        # see: the hand is a free body welded to the mocap target, so that it truly moves.
        body = f"""<body name="{n.target}" mocap="true" pos="{_f(pos)}" quat="{_f(quat)}"/>
  <body name="{n.body}" pos="{_f(pos)}" quat="{_f(quat)}" gravcomp="1">
    <freejoint name="{n.body}/free"/>{inner}
  </body>"""
        equality += f'\n<weld body1="{n.target}" body2="{n.body}" solref="0.004 1"/>'
    else:
        body = f"""<body name="{n.body}" pos="{_f(pos)}" quat="{_f(quat)}">{inner}
  </body>"""
    kp = max(50.0, 20.0 * squeeze / max(hand.max_opening, 1e-3))
    actuator = "\n".join(
        f'<position name="{a}" joint="{j}" kp="{kp:.6g}" ctrlrange="0 {half_open:.6g}" '
        f'forcerange="{-squeeze:g} {squeeze:g}"/>'
        for a, j in zip(n.actuators, n.joints, strict=True))
    contact = f'<exclude body1="{n.fingers[0]}" body2="{n.fingers[1]}"/>'
    return Mjcf(body=body, actuator=actuator, equality=equality, contact=contact)


def finger_travel(hand: HandGeometry, opening: float) -> float:
    """Joint value (m of travel per finger from fully open) that leaves the pads
    ``opening`` apart."""
    return float(np.clip((hand.max_opening - opening) / 2, 0.0, hand.max_opening / 2))
