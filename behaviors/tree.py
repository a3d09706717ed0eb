"""The pick tree (docs/app.md "The pick tree"):

    E-stop released? (EternalGuard)
    └── Drivers alive? (EternalGuard)
        └── Pick (Sequence)
            ├── Receive target → Drive to the target (base only)
            ├── Model (Selector): supplied with the task | Re-orbit with more views (Retry)
            │   └── Orbit → Build model   (each in a Timeout)
            ├── Re-plan without the failed grasp (Retry)
            │   └── Plan → Drive → Correct → Approach | (Back off → Correct → Approach)
            │       → Close gripper → Lift
            ├── Carry → Place → Go home

The guards read the blackboard keys `estop` and `drivers_ok` (written by the daemon from
the tick thread before each tick); when one turns false the whole subtree is stopped
(every pending motion cancelled) and the tree fails. Retries only repeat failures the
recovery can fix (`RETRYABLE`): a missing camera is not retried, an empty grasp is.
"""

from __future__ import annotations

import uuid

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Access, Status
from py_trees.composites import Selector, Sequence

from . import stages as st
from .orbit import Orbit
from .ports import RobotPort
from .settings import PickSettings
from .stage import Context, StageTimeout

MODEL_RETRYABLE = frozenset({"model_failed", "orbit_unreachable", "camera_failed", "timeout"})
GRASP_RETRYABLE = frozenset({"grasp_empty", "grasp_slipped", "unreachable", "arm_refused",
                             "timeout"})


class RetryOn(py_trees.decorators.Retry):
    """Retry that gives up at once when the child's `failure` code is not one the retry
    can fix."""

    def __init__(self, ctx: Context, name: str, child: Behaviour, attempts: int,
                 codes: frozenset[str]) -> None:
        super().__init__(name, child, attempts)
        self.codes = codes
        self.bb = self.attach_blackboard_client(name, namespace=ctx.ns)
        self.bb.register_key(key="failure", access=Access.READ)

    def update(self) -> Status:
        if self.decorated.status == Status.FAILURE:
            try:
                code = self.bb.get("failure")["code"]
            except (KeyError, TypeError):
                code = None
            if code not in self.codes:
                self.feedback_message = f"not retried ({code})"
                return Status.FAILURE
        return super().update()


def namespace() -> str:
    return f"/task_{uuid.uuid4().hex[:12]}"


def build_pick_tree(port: RobotPort, settings: PickSettings, ns: str | None = None
                    ) -> tuple[Behaviour, Context]:
    """The root of one task's tree and its context (blackboard namespace `ctx.ns`)."""
    ctx = Context(port, settings, ns or namespace())
    t = settings.timeouts

    def timed(stage: st.Stage) -> Behaviour:
        return StageTimeout(ctx, stage.stage, stage, t.get(stage.stage, 60.0))

    model = Selector("Model", memory=True, children=[
        st.ModelSupplied(ctx, "Model supplied with the task"),
        RetryOn(ctx, "Re-orbit with more views",
                Sequence("Orbit and model", memory=True, children=[
                    timed(Orbit(ctx)), timed(st.BuildModel(ctx))]),
                settings.model_retries + 1, MODEL_RETRYABLE),
    ])
    approach = Selector("Approach or recover", memory=True, children=[
        timed(st.Approach(ctx)),
        Sequence("Back off and re-correct", memory=True, children=[
            timed(st.BackOff(ctx)), timed(st.Correct(ctx, "Re-correct")),
            timed(st.Approach(ctx, "Approach again"))]),
    ])
    grasp = RetryOn(ctx, "Re-plan without the failed grasp",
                    Sequence("Grasp", memory=True, children=[
                        timed(st.PlanGrasp(ctx)), timed(st.DriveBase(ctx)),
                        timed(st.Correct(ctx)), approach, timed(st.CloseGripper(ctx)),
                        timed(st.Lift(ctx))]),
                    settings.grasp_retries + 1, GRASP_RETRYABLE)
    pick = Sequence("Pick", memory=True, children=[
        st.ReceiveTarget(ctx, "Receive target"),
        timed(st.DriveToObserve(ctx, "Drive to the target")),
        model, grasp,
        timed(st.Carry(ctx)), timed(st.Place(ctx)), timed(st.GoHome(ctx))])
    return guarded(ctx, pick), ctx


def guarded(ctx: Context, child: Behaviour) -> Behaviour:
    """`child` under the two EternalGuards (latched e-stop, driver liveliness)."""
    drivers = py_trees.decorators.EternalGuard(
        "Drivers alive?", child, condition=lambda blackboard: bool(
            blackboard.get(f"{ctx.ns}/drivers_ok")),
        blackboard_keys={f"{ctx.ns}/drivers_ok"})
    return py_trees.decorators.EternalGuard(
        "E-stop released?", drivers, condition=lambda blackboard: not blackboard.get(
            f"{ctx.ns}/estop"),
        blackboard_keys={f"{ctx.ns}/estop"})


class Inputs:
    """The daemon's blackboard client of one task: the keys it writes before each tick
    (WRITE) and those it reports from (READ)."""

    KEYS = ("task", "pose", "pose_cov", "estop", "drivers_ok")
    READS = ("report", "failure", "cloud", "grasp")

    def __init__(self, ctx: Context) -> None:
        self.ns = ctx.ns
        self.bb = py_trees.blackboard.Client(name=f"daemon{ctx.ns}", namespace=ctx.ns)
        for key in self.KEYS:
            self.bb.register_key(key=key, access=Access.WRITE)
        for key in self.READS:
            self.bb.register_key(key=key, access=Access.READ)

    def write(self, **values: object) -> None:
        for key, value in values.items():
            self.bb.set(key, value)

    def read(self, key: str, default: object = None) -> object:
        try:
            return self.bb.get(key)
        except KeyError:
            return default

    def clear(self) -> None:
        """Forget every key of this task's namespace (the blackboard is process-wide)."""
        storage = py_trees.blackboard.Blackboard.storage
        for key in [k for k in storage if k.startswith(self.ns + "/")]:
            py_trees.blackboard.Blackboard.unset(key)
