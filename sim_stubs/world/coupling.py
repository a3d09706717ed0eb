"""The loop between the emulators and the physics (docs/sim.md, "The hand and the gripper
encoder", "Collisions").

:meth:`Coupling.sync` reads the arm emulator's joint state and the base emulator's true
pose at the arm emulator's clock, advances the world to that time and feeds the physics
back into the arm emulator:

- gripper: while the gripper motor closes, the fingers' servo follows its encoder; when
  both pads are about to meet the object the motor is blocked (``block_motor``) at the
  encoder of the gap where they meet it, and once they touch it the fingers squeeze with
  their force limit; fingers that cannot follow a closing motor (too weak, an obstacle)
  block it where they are. The block follows the fingers if they close further, and is
  removed when the motor opens again, the fingers close on nothing, or the object has
  left both pads for ``LOST_TIME`` (it slipped out: the motor closes on). An empty grasp
  closes fully.
- collisions: a robot part driven into the table or the object outside a grasp crashes
  the motor that drives it there (``crash_motor``) once per contact episode (again only if
  the contact gets ``RECRASH_DEPTH`` deeper); a contact the base's motion drives is a bump:
  the base's wheels stall for ``STALL_TIME``, again only if it gets deeper, so that the
  base can back off. A contact that nothing drives (the arm stopped against the table)
  crashes nothing; an episode ends when no robot part touches anything.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import arm
from .emulators import BaseLike, KatanaLike
from .physics import SQUEEZE_TARGET, Collision, StepReport, World

log = logging.getLogger(__name__)

OPEN_MARGIN = 200
"""ticks: the fingers closed this much beyond the encoder move the block after them."""
LAG_TICKS = 1900
"""ticks (≈ 2 mm): fingers this far behind a closing motor hold it there."""
OPEN_TICKS = 20
"""ticks: the gripper encoder rising this much between two syncs means it opens."""
LOST_TIME = 0.3
"""s (simulated) after a block at the object without both pads on it: given up."""
APPROACH_PUSH = 0.001
"""m: once blocked, each finger aims this far into the object until both pads touch."""
CLOSED_GAP = 0.001
"""m: fingers closer than this hold nothing."""
RECRASH_DEPTH = 0.002
"""m: a contact this much deeper than at its crash crashes again."""
STALL_TIME = 0.5
"""s (simulated) a bump stalls the base's wheels."""
MAX_LAG = 2.0
"""s (simulated): the physics skips ahead instead of catching up beyond this."""
THROTTLE_WINDOW = 0.5
"""s (wall) over which the physics loop's load is measured."""
BUSY_HIGH = 0.8
"""Share of the wall time spent stepping above which the emulators' clocks slow down."""
BUSY_LOW = 0.4
"""… below which they speed up again (to the requested time scale)."""


@dataclass
class CouplingStats:
    """Counters: syncs, simulated seconds skipped when the machine was too slow, crashes
    and blocks sent to the arm emulator, bumps that stalled the base, whether the
    emulators' clocks run slower than requested now, the gripper encoder of the block in
    force (None: none), the last collisions seen, those that made the last crash or bump."""

    syncs: int = 0
    skipped: float = 0.0
    crashes: int = 0
    blocks: int = 0
    bumps: int = 0
    throttled: bool = False
    last_block: int | None = None
    last_collisions: tuple[Collision, ...] = field(default_factory=tuple)
    last_crash: tuple[Collision, ...] = field(default_factory=tuple)


class Coupling:
    """Couples one :class:`World` with an arm emulator and (optionally) a base emulator."""

    def __init__(self, world: World, katana: KatanaLike, base: BaseLike | None = None) -> None:
        self.world = world
        self.katana = katana
        self.base = base
        self.stats = CouplingStats()
        self._started = False
        self._t0 = 0.0
        self._last_grip_enc: int | None = None
        self._block: int | None = None  # gripper encoder of the active block
        self._squeezing = False  # both pads reached the object since the block
        self._touch_time = 0.0  # simulated s when the pads last touched (or the block began)
        self._near_time = 0.0  # simulated s when the object was last near a pad
        self._crash_depth: float | None = None  # depth at the last crash, None: no contact
        self._stall_until: float | None = None  # simulated s when a bump's stall ends
        self._bump_depth: float | None = None  # depth at the last bump, None: no contact
        self._max_opening = world.config.hand.max_opening

    def _inputs(self) -> tuple[float, np.ndarray, tuple[float, float, float], int]:
        t = self.katana.now()
        q = arm.ros_from_kni(self.katana.joint_angles())
        grip = int(self.katana.motor_encoders()[arm.GRIPPER_MOTOR])
        base = self.base.true_pose() if self.base is not None else self.world.config.base_start
        return t, q, base, grip

    def sync(self) -> StepReport:
        """One round: read the emulators, step the world to their time, feed back; the
        world's report of the round."""
        t, q, base, grip = self._inputs()
        w = self.world
        with w.lock:
            if not self._started:
                self._started, self._t0 = True, t
                w.teleport(q, base)
                self._last_grip_enc = grip
            sim_t = t - self._t0
            if sim_t - w.time > MAX_LAG:
                self.stats.skipped += sim_t - w.time - MAX_LAG
                w.skip_to(sim_t - MAX_LAG)
            report = w.advance(sim_t, q, base, self._grip_target(grip))
        self.stats.syncs += 1
        self._gripper_feedback(grip, report)
        self._collision_feedback(report)
        self._last_grip_enc = grip
        return report

    # ---- gripper ---------------------------------------------------------------------

    def _grip_target(self, grip: int) -> float:
        if self._block is not None and self._squeezing:
            return SQUEEZE_TARGET
        target = arm.opening_from_encoder(grip, self._max_opening) / 2
        return target - APPROACH_PUSH if self._block is not None else target

    def _gripper_feedback(self, grip: int, report: StepReport) -> None:
        reached = arm.encoder_from_opening(report.opening, self._max_opening)
        if self._block is None:
            if self._last_grip_enc is None or grip >= self._last_grip_enc:
                return  # not closing
            g1, g2 = report.pad_gaps
            if g1 is not None and g2 is not None:  # about to meet the object: stop there
                meet = report.opening - max(g1, 0.0) - max(g2, 0.0)
                self._set_block(arm.encoder_from_opening(meet, self._max_opening), report.time)
            elif reached > grip + LAG_TICKS:  # the fingers cannot follow the motor
                self._set_block(reached, report.time)
                self._squeezing = True
            return
        if self._last_grip_enc is not None and grip > self._last_grip_enc + OPEN_TICKS:
            self._unblock()  # the motor opens
            return
        if all(report.pad_contact):
            self._squeezing, self._touch_time = True, report.time
        if any(g is not None for g in report.pad_gaps):
            self._near_time = report.time
        if self._squeezing:
            if report.opening < CLOSED_GAP:
                self._unblock()  # closed on nothing (the object slipped out)
            elif report.time - self._near_time > LOST_TIME:
                # the object left the hand: nothing holds the fingers any more, so the
                # motor closes on to its target (with a weak squeeze the fingers alone
                # would not move far enough to say so)
                self._unblock()
            elif reached < grip - OPEN_MARGIN:
                self._set_block(reached, report.time)  # the fingers closed further
        elif report.time - self._touch_time > LOST_TIME:
            self._unblock()  # the object was not where the pads were to meet it

    def _set_block(self, encoder: int, now: float) -> None:
        if self._block is None:
            self.stats.blocks += 1
            self._touch_time, self._squeezing, self._near_time = now, False, now
        self._block = self.stats.last_block = encoder
        self.katana.block_motor(arm.GRIPPER_MOTOR, encoder)

    def _unblock(self) -> None:
        self._block = self.stats.last_block = None
        self._squeezing = False
        self.katana.block_motor(arm.GRIPPER_MOTOR, None)

    # ---- collisions ------------------------------------------------------------------

    def _collision_feedback(self, report: StepReport) -> None:
        hits = report.collisions
        if hits:
            self.stats.last_collisions = hits
        else:
            self._crash_depth = self._bump_depth = None  # every contact episode is over
        self._base_feedback([c for c in hits if c.driven and c.motor is None], report.time)
        arm_hits = [c for c in hits if c.driven and c.motor is not None]
        if not arm_hits:
            return
        worst = max(arm_hits, key=lambda c: c.depth)
        if self._crash_depth is None or worst.depth > self._crash_depth + RECRASH_DEPTH:
            assert worst.motor is not None
            self.katana.crash_motor(worst.motor)
            self.stats.crashes += 1
            self.stats.last_crash = tuple(arm_hits)
            self._crash_depth = worst.depth

    def _base_feedback(self, hits: list[Collision], now: float) -> None:
        """A bump stalls the base for STALL_TIME; again only if the contact gets deeper."""
        if self.base is None:
            return
        if self._stall_until is not None and now >= self._stall_until:
            self._stall_until = None
            self.base.stall(False)
        depth = max((c.depth for c in hits), default=None)
        if depth is not None and (self._bump_depth is None
                                  or depth > self._bump_depth + RECRASH_DEPTH):
            self._bump_depth, self._stall_until = depth, now + STALL_TIME
            self.stats.bumps += 1
            self.stats.last_crash = tuple(hits)
            self.base.stall(True)


class CouplingThread:
    """Runs :meth:`Coupling.sync` every ``period`` s of wall time in a daemon thread.

    With ``throttle``, the emulators' clocks slow down when the machine cannot step the
    physics as fast as they run (the loop busy more than ``BUSY_HIGH`` of the wall time),
    never below ``min(1, requested)``, and speed up again to the requested time scale when
    there is room (busy less than ``BUSY_LOW``): a loaded machine makes the simulation
    slower, not coarser. :attr:`time_scale` is the current one.
    """

    def __init__(self, coupling: Coupling, period: float = 0.005, throttle: bool = True
                 ) -> None:
        self.coupling = coupling
        self.period = period
        self.throttle = throttle
        self.requested = float(coupling.katana.time_scale)
        self.time_scale = self.requested
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="sim-world-physics")
        self._thread.start()

    def _run(self) -> None:
        window_start, busy = time.monotonic(), 0.0
        try:
            while not self._stop.is_set():
                start = time.monotonic()
                self.coupling.sync()
                busy += time.monotonic() - start
                if time.monotonic() - window_start >= THROTTLE_WINDOW:
                    self._adapt(busy / (time.monotonic() - window_start))
                    window_start, busy = time.monotonic(), 0.0
                self._stop.wait(max(0.0, self.period - (time.monotonic() - start)))
        except BaseException as exc:  # noqa: BLE001 - kept for close() and the world query
            log.exception("the simulated world's physics thread stopped")
            self.error = exc

    def _adapt(self, busy: float) -> None:
        if not self.throttle:
            return
        floor = min(1.0, self.requested)
        scale = self.time_scale
        if busy > BUSY_HIGH:
            scale = max(floor, scale * 0.7)
        elif busy < BUSY_LOW:
            scale = min(self.requested, scale * 1.25)
        if scale != self.time_scale:
            self.time_scale = scale
            self.coupling.stats.throttled = scale < self.requested
            for emulator in (self.coupling.katana, self.coupling.base):
                if emulator is not None:
                    emulator.time_scale = scale  # type: ignore[misc]

    def close(self) -> None:
        """Stop the loop (idempotent)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
