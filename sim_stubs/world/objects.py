"""Objects that stand on the world's table: a textured mesh to draw and convex parts with
mass for the physics (docs/sim.md, "Objects").

This is the small interface the world builds on (:class:`WorldObject`, :func:`world_object`,
:data:`OBJECT_NAMES`). The drawn mesh is the perception world's textured mesh
(:mod:`sim_stubs.objects`), so images of the simulated robot look like the perception
benchmark's; the collision shape is a union of convex parts approximating the same solid.

Frame: the object's own frame has its footprint centred on the origin and stands on z = 0
(z up), m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_stubs.objects import BUILTIN_OBJECTS, ObjectMesh, builtin_object


@dataclass(frozen=True)
class ConvexPart:
    """One convex collision part in the object frame, sized as MuJoCo sizes its primitives:
    ``kind`` "box" (``size`` = half extents), "cylinder" / "capsule" (radius, half length
    along the part's z), "sphere" (radius), "ellipsoid" (radii) or "hull" (``vertices``, m);
    centred at ``pos`` (m) and turned by ``quat`` (w, x, y, z). The physics object set's
    parts have the same fields, so they can stand in for these."""

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    vertices: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True, eq=False)
class WorldObject:
    """An object of the world: ``name``, total ``mass`` (kg), the convex ``parts`` the
    physics collides, the textured ``mesh`` the camera sees (None: the parts themselves
    are drawn, with a seeded texture), the Coulomb ``friction``."""

    name: str
    mass: float
    parts: tuple[ConvexPart, ...]
    mesh: ObjectMesh | None
    friction: float = 0.5


def _physics_set() -> dict[str, object]:
    from sim_stubs.physics import OBJECTS

    return OBJECTS


OBJECT_NAMES = tuple(BUILTIN_OBJECTS) + tuple(n for n in _physics_set() if n not in BUILTIN_OBJECTS)
"""Names accepted by :func:`world_object`: the perception world's textured objects, then
the physics object set's (drawn as their parts with a seeded texture)."""


def _ring(radius_in: float, radius_out: float, z0: float, z1: float, count: int
          ) -> list[ConvexPart]:
    """A tube wall as ``count`` boxes around z (m)."""
    width = 2 * radius_out * math.tan(math.pi / count) * 1.05
    parts = []
    for i in range(count):
        a = 2 * math.pi * i / count
        r = (radius_in + radius_out) / 2
        parts.append(ConvexPart("box", ((radius_out - radius_in) / 2, width / 2, (z1 - z0) / 2),
                                (r * math.cos(a), r * math.sin(a), (z0 + z1) / 2),
                                (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))))
    return parts


def _parts(name: str) -> tuple[tuple[ConvexPart, ...], float]:  # noqa: C901
    """Convex parts and mass (kg) approximating the built-in mesh ``name``."""
    if name == "box":
        return (ConvexPart("box", (0.015, 0.060, 0.030), (0.0, 0.0, 0.030)),), 0.15
    if name == "cylinder":
        return (ConvexPart("cylinder", (0.025, 0.050), (0.0, 0.0, 0.050)),), 0.20
    if name == "container":
        return (ConvexPart("cylinder", (0.020, 0.033), (0.0, 0.0, 0.033)),
                ConvexPart("cylinder", (0.016, 0.006), (0.0, 0.0, 0.069)),
                ConvexPart("cylinder", (0.011, 0.010), (0.0, 0.0, 0.080))), 0.12
    if name == "mug":
        handle_t = 0.006
        parts = [ConvexPart("cylinder", (0.040, 0.003), (0.0, 0.0, 0.003)),
                 *_ring(0.036, 0.040, 0.006, 0.090, 16),
                 ConvexPart("box", (0.015, handle_t, handle_t), (0.053, 0.0, 0.020)),
                 ConvexPart("box", (0.015, handle_t, handle_t), (0.053, 0.0, 0.075)),
                 ConvexPart("box", (handle_t, handle_t, 0.0335), (0.068, 0.0, 0.0475))]
        return tuple(parts), 0.30
    raise ValueError(f"unknown object '{name}' (known: {', '.join(OBJECT_NAMES)})")


def world_object(name: str) -> WorldObject:
    """The world object called ``name`` (one of :data:`OBJECT_NAMES`)."""
    if name in BUILTIN_OBJECTS:
        parts, mass = _parts(name)
        return WorldObject(name, mass, parts, builtin_object(name))
    phys = _physics_set().get(name)
    if phys is None:
        raise ValueError(f"unknown object '{name}' (known: {', '.join(OBJECT_NAMES)})")
    own = tuple(ConvexPart(p.kind, tuple(p.size), tuple(p.pos), tuple(p.quat),  # type: ignore[attr-defined]
                           tuple(map(tuple, p.vertices))) for p in phys.parts)  # type: ignore[attr-defined]
    return WorldObject(name, float(phys.mass()), own, None, 0.5)  # type: ignore[attr-defined]


def part_volume(part: ConvexPart) -> float:
    """Volume of one part (m³), for splitting an object's mass over its parts."""
    s = part.size
    if part.kind == "box":
        return 8 * s[0] * s[1] * s[2]
    if part.kind == "cylinder":
        return math.pi * s[0] ** 2 * 2 * s[1]
    if part.kind == "capsule":
        return math.pi * s[0] ** 2 * 2 * s[1] + 4 / 3 * math.pi * s[0] ** 3
    if part.kind == "sphere":
        return 4 / 3 * math.pi * s[0] ** 3
    if part.kind == "ellipsoid":
        return 4 / 3 * math.pi * s[0] * s[1] * s[2]
    if part.kind == "hull":
        from scipy.spatial import ConvexHull

        return float(ConvexHull(np.asarray(part.vertices, dtype=float)).volume)
    raise ValueError(f"unknown part kind '{part.kind}'")
