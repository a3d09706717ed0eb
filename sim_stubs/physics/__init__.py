"""Physics of grasping: the hand of docs/method.md §6 in MuJoCo, an object set, the
lift-and-shake test.

Used by ``python -m grasp.bench physics`` and by the simulated robot world
(docs/method.md, "The physics lift test"). Modules, each with one job:

- :mod:`~sim_stubs.physics.parts`: convex parts with mass (MuJoCo primitives and hulls);
- :mod:`~sim_stubs.physics.objects`: ``OBJECTS`` (name → :class:`PhysObject`),
  ``CATEGORIES``, ``object_mjcf(obj, name, pos, quat, friction)``,
  ``sample_surface(obj, n, seed=, pose=, visible_from=)``;
- :mod:`~sim_stubs.physics.hand`: ``hand_mjcf(hand, name=, squeeze=, friction=, mocap=)``,
  ``hand_names(name)``, ``finger_travel(hand, opening)``;
- :mod:`~sim_stubs.physics.mjcf`: ``Mjcf`` pieces and ``scene_xml(*pieces)`` (table at z = 0);
- :mod:`~sim_stubs.physics.view`: ``robot_cloud(obj, pose, seed=)`` (visible surface, the
  paper's noise, the table cut), ``orbit_cameras``, ``visible``;
- :mod:`~sim_stubs.physics.lift`: ``LiftScene(obj, xy=, yaw=, hand=, squeeze=, friction=)``
  with ``settle() -> pose`` and ``lift(grasp_pose, width) -> LiftOutcome``.

MuJoCo is imported only where a model is built, so the object set is usable without it.
"""

from sim_stubs.physics.hand import finger_travel, hand_mjcf, hand_names
from sim_stubs.physics.mjcf import Mjcf, scene_xml
from sim_stubs.physics.objects import CATEGORIES, OBJECTS, PhysObject, object_mjcf, sample_surface

__all__ = ["CATEGORIES", "Mjcf", "OBJECTS", "PhysObject", "finger_travel", "hand_mjcf",
           "hand_names", "object_mjcf", "sample_surface", "scene_xml"]
