"""The simulated robot: one MuJoCo world (floor, table, object, Pioneer-like base, Katana
6M180 arm, two-finger hand, wrist camera) driven by the Katana and base emulators, so that
the real drivers run the real robot's software against physics (docs/sim.md).

    robot = launch(SimConfig(object="box", seed=1, robot="sim", time_scale=5.0))
    robot.katana_port, robot.base_port     # what the drivers open
    robot.picture("world.png")             # the world from the fixed viewpoint
    robot.close()

``python -m sim_stubs.world [--object NAME] [--seed S] [--robot NAME] [--listen EP]``
runs it standalone and prints the Zenoh endpoint on its first line.
"""

from .config import TableSpec, WorldConfig, default_tool_from_camera
from .launch import SimConfig, SimRobot, launch
from .objects import OBJECT_NAMES, WorldObject, world_object

__all__ = ["OBJECT_NAMES", "SimConfig", "SimRobot", "TableSpec", "WorldConfig", "WorldObject",
           "default_tool_from_camera", "launch", "world_object"]
