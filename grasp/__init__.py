"""Two-finger grasp planning on an imperfect oriented-point model (docs/method.md).

An oriented cloud (points with outward normals, metres, the cloud's frame, gravity −z by
default) goes in; ranked grasps come out, each a 4×4 pose (origin midway between the pads,
x the closing axis, z the approach, y = z × x) with its width and the scores F1 (contact
area), F2 (gravity balance) and F3 (the arm's reach, from a pluggable term).

Module map: ``cloud`` (the validated value type), ``ply`` (files), ``config`` (every
parameter, TOML), ``thinning`` → ``voxelize`` → ``solid`` → ``model`` (the voxel model),
``frames`` and ``candidates`` (candidate grasps), ``contact`` (F1), ``balance`` (F2),
``collision`` (hand against object and table), ``reach`` (the F3 protocol), ``planner``
(the pipeline and ranking), ``render`` (pictures), ``shapes`` and ``bench`` (the paper's
test shapes and benchmarks). All pure functions over numpy arrays: no devices, no network.

    >>> from grasp import plan, make_shape
    >>> result = plan(make_shape("box"), table=0.0)
    >>> result.grasps[0].width  # doctest: +SKIP
    0.028
"""

from grasp.cloud import CloudError, OrientedCloud
from grasp.config import ConfigError, HandGeometry, PlannerConfig, load_config
from grasp.planner import Grasp, PlanResult, plan
from grasp.ply import read_ply, write_ply
from grasp.reach import ApproachPlane, ReachTerm
from grasp.shapes import make_shape

__all__ = [
    "ApproachPlane", "CloudError", "ConfigError", "Grasp", "HandGeometry", "OrientedCloud",
    "PlanResult", "PlannerConfig", "ReachTerm", "load_config", "make_shape", "plan",
    "read_ply", "write_ply",
]
