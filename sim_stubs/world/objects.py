"""Objects that stand on the world's table: convex parts with mass for the physics and what
the camera sees (docs/sim.md, "Objects").

The physics is the physics object set's (:mod:`sim_stubs.physics`): an object is a
:class:`~sim_stubs.physics.PhysObject`, a union of convex parts with densities. The four
objects of the perception world (``box``, ``container``, ``cylinder``, ``mug``) are drawn
with its textured meshes (:mod:`sim_stubs.objects`), so that images of the simulated robot
look like the perception benchmark's, and collide as convex parts approximating the same
solids; every other object of the physics set is drawn as its parts with a seeded texture.

Frame: the object's own frame has its footprint centred on the origin and stands on z = 0
(z up), m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_stubs.objects import BUILTIN_OBJECTS, ObjectMesh, builtin_object
from sim_stubs.physics import OBJECTS, PhysObject
from sim_stubs.physics.parts import Part, box, cylinder, hull, quat_about


@dataclass(frozen=True, eq=False)
class WorldObject:
    """An object of the world: its physics (``phys``: name, convex parts with densities),
    the textured ``mesh`` the camera sees (None: the parts themselves are drawn, with a
    seeded texture) and the Coulomb ``friction`` µ of its surface."""

    phys: PhysObject
    mesh: ObjectMesh | None = None
    friction: float = 0.5

    @property
    def name(self) -> str:
        return self.phys.name

    @property
    def parts(self) -> tuple[Part, ...]:
        return self.phys.parts

    @property
    def mass(self) -> float:
        """kg."""
        return self.phys.mass()


OBJECT_NAMES = tuple(BUILTIN_OBJECTS) + tuple(n for n in OBJECTS if n not in BUILTIN_OBJECTS)
"""Names accepted by :func:`world_object`: the perception world's textured objects, then
the physics object set's."""


def _wall(radius_in: float, radius_out: float, z0: float, z1: float, staves: int,
          density: float) -> list[Part]:
    """A tube wall about z as ``staves`` boxes (m)."""
    chord = 2 * radius_out * math.tan(math.pi / staves) * 1.05
    mid = (radius_in + radius_out) / 2
    return [box(radius_out - radius_in, chord, z1 - z0,
                (mid * math.cos(a), mid * math.sin(a), (z0 + z1) / 2), quat_about("z", a),
                density)
            for a in (2 * math.pi * k / staves for k in range(staves))]


def _builtin_parts(name: str) -> tuple[Part, ...]:
    """Convex parts approximating the perception world's mesh ``name`` (densities give
    0.15 kg for the box, 0.10 kg the container, 0.20 kg the cylinder, 0.15 kg the mug);
    () for a mesh without parts of its own here."""
    if name == "box":
        return (box(0.030, 0.120, 0.060, (0.0, 0.0, 0.030), density=694.0),)
    if name == "cylinder":
        return (cylinder(0.050, 0.100, (0.0, 0.0, 0.050), density=1019.0),)
    if name == "container":
        return (cylinder(0.040, 0.066, (0.0, 0.0, 0.033), density=1000.0),
                cylinder(0.032, 0.012, (0.0, 0.0, 0.069), density=1000.0),
                cylinder(0.022, 0.020, (0.0, 0.0, 0.080), density=1000.0))
    if name == "mug":
        t = 0.012  # handle bar thickness
        return (cylinder(0.080, 0.006, (0.0, 0.0, 0.003), density=1100.0),
                *_wall(0.036, 0.040, 0.006, 0.090, 16, 1100.0),
                box(0.030, t, t, (0.053, 0.0, 0.020), density=1100.0),
                box(0.030, t, t, (0.053, 0.0, 0.075), density=1100.0),
                box(t, t, 0.067, (0.068, 0.0, 0.0475), density=1100.0))
    return ()


def world_object(name: str) -> WorldObject:
    """The world object called ``name`` (one of :data:`OBJECT_NAMES`). A perception object
    without parts of its own here collides as the convex hull of its mesh."""
    if name in BUILTIN_OBJECTS:
        mesh = builtin_object(name)
        parts = _builtin_parts(name) or (hull(mesh.vertices),)
        return WorldObject(PhysObject(name, "perception", parts), mesh)
    if name not in OBJECTS:
        raise ValueError(f"unknown object '{name}' (known: {', '.join(OBJECT_NAMES)})")
    return WorldObject(OBJECTS[name])
