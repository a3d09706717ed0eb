"""The physics object set: everyday objects as unions of convex parts with mass, built in code.

Frame of every object: its rest pose on the table plane z = 0 (the lowest point at z = 0,
footprint roughly centred on the z axis), metres, REP-103 axes. Densities in kg/m³ make the
masses (30–600 g) and put the heavy parts where they are (a mallet's head, a drill's
battery), so that the centre of mass need not be where a uniform-density model puts it.

API used by the benchmark and by the simulated world:

- :data:`OBJECTS`: name → :class:`PhysObject` (at least 24 of them, see :data:`CATEGORIES`);
- :func:`object_mjcf`: the object as an MJCF free body (``<geom>``s, mesh assets);
- :func:`sample_surface`: its true outer surface as an oriented cloud (object frame, or
  posed; optionally only what cameras at given positions see — :mod:`sim_stubs.physics.view`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.cloud import OrientedCloud
from sim_stubs.physics.mjcf import Mjcf
from sim_stubs.physics.parts import (
    IDENTITY,
    Part,
    box,
    capsule,
    cylinder,
    ellipsoid,
    hull,
    quat_about,
    sphere,
)

Array = NDArray[np.float64]
_LYING_Y = quat_about("x", math.pi / 2)  # a cylinder's axis (its z) turned onto y
_LYING_X = quat_about("y", math.pi / 2)  # … onto x


@dataclass(frozen=True)
class PhysObject:
    """An object: convex ``parts`` (object frame, rest pose on z = 0) and what it stands for."""

    name: str
    category: str
    parts: tuple[Part, ...]
    description: str = ""

    def mass(self) -> float:
        """Total mass (kg), from the parts' volumes (overlaps counted twice, as MuJoCo does)."""
        return float(sum(_volume(p) * p.density for p in self.parts))


def _volume(p: Part) -> float:
    s = p.size
    if p.kind == "box":
        return 8 * s[0] * s[1] * s[2]
    if p.kind == "cylinder":
        return math.pi * s[0] ** 2 * 2 * s[1]
    if p.kind == "capsule":
        return math.pi * s[0] ** 2 * 2 * s[1] + 4 / 3 * math.pi * s[0] ** 3
    if p.kind == "sphere":
        return 4 / 3 * math.pi * s[0] ** 3
    if p.kind == "ellipsoid":
        return 4 / 3 * math.pi * s[0] * s[1] * s[2]
    from scipy.spatial import ConvexHull

    return float(ConvexHull(np.asarray(p.vertices)).volume)


def _prism(section_xz: list[tuple[float, float]], length_y: float) -> list[tuple[float, ...]]:
    """Vertices of a prism: a convex polygon in (x, z) extruded ±length/2 along y."""
    return [(x, s * length_y / 2, z) for x, z in section_xz for s in (-1, 1)]


def _hexagon_prism_y(across_flats: float, length: float) -> list[tuple[float, ...]]:
    r = across_flats / math.sqrt(3)  # circumradius; a flat at the bottom
    section = [(r * math.cos(a), across_flats / 2 + r * math.sin(a))
               for a in np.radians([0, 60, 120, 180, 240, 300])]
    return _prism(section, length)


def _arc_capsules(radius: float, diameter: float, degrees: float, pieces: int,
                  density: float) -> list[Part]:
    """Capsules along an arc in the xy plane (a banana), lying on the table."""
    parts = []
    angles = np.radians(np.linspace(-degrees / 2, degrees / 2, pieces + 1))
    for a0, a1 in zip(angles[:-1], angles[1:], strict=True):
        p0 = radius * np.array([math.cos(a0), math.sin(a0)])
        p1 = radius * np.array([math.cos(a1), math.sin(a1)])
        mid, length = 0.5 * (p0 + p1), float(np.linalg.norm(p1 - p0))
        heading = math.atan2(*(p1 - p0)[::-1])
        # the capsule's z onto x, then turned about z to the chord's heading
        q = _mul(quat_about("z", heading), _LYING_X)
        parts.append(capsule(diameter, length, (mid[0] - radius, mid[1], diameter / 2), q,
                             density))
    return parts


def _mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def _mug() -> list[Part]:
    outer, wall, height, staves = 0.035, 0.005, 0.080, 14
    parts = [cylinder(2 * outer - 0.002, 0.006, (0, 0, 0.003), density=1100)]
    mid = outer - wall / 2
    chord = 2 * math.pi * outer / staves * 1.08
    for k in range(staves):
        a = 2 * math.pi * k / staves
        parts.append(box(wall, chord, height, (mid * math.cos(a), mid * math.sin(a), height / 2),
                         quat_about("z", a), 1100))
    parts += [  # the handle on +x: two arms and a grip
        box(0.024, 0.012, 0.008, (outer + 0.010, 0, 0.066), density=1100),
        box(0.024, 0.012, 0.008, (outer + 0.010, 0, 0.018), density=1100),
        box(0.008, 0.012, 0.056, (outer + 0.020, 0, 0.042), density=1100),
    ]
    return parts


def _objects() -> list[PhysObject]:
    o = []

    def add(name, category, parts, description=""):
        o.append(PhysObject(name, category, tuple(parts), description))

    # boxes
    add("paper-box", "box", [box(0.030, 0.120, 0.060, (0, 0, 0.030), density=500)],
        "the seed paper's box, 30 × 120 × 60 mm")
    add("notched-box", "box", [box(0.030, 0.120, 0.035, (0, 0, 0.0175), density=500),
                               box(0.030, 0.050, 0.025, (0, -0.035, 0.0475), density=500),
                               box(0.030, 0.050, 0.025, (0, 0.035, 0.0475), density=500)],
        "the paper's box with a 20 mm notch in the middle of its top")
    add("cube-40", "box", [box(0.040, 0.040, 0.040, (0, 0, 0.020), density=600)])
    add("block-47", "near-opening", [box(0.047, 0.047, 0.090, (0, 0, 0.045), density=400)],
        "a square block 47 mm across: the 50 mm hand barely opens around it")
    add("soap", "low", [box(0.080, 0.045, 0.028, (0, 0, 0.014), density=900)])
    # thin and narrow
    add("slab-10", "near-10mm", [box(0.010, 0.110, 0.040, (0, 0, 0.020), density=700)],
        "a 10 mm thick slab standing on its long edge")
    add("plate-flat", "low", [box(0.070, 0.044, 0.015, (0, 0, 0.0075), density=1300)],
        "a 15 mm thin plate (a phone) lying flat")
    add("book-12", "thin-plate", [box(0.012, 0.090, 0.070, (0, 0, 0.035), density=600)],
        "a 12 mm thin plate standing upright")
    add("remote", "low", [box(0.150, 0.044, 0.022, (0, 0, 0.011), density=700)])
    # cylinders, bottles, balls
    add("bottle-tall", "tall-narrow", [cylinder(0.036, 0.130, (0, 0, 0.065), density=450),
                                       cylinder(0.020, 0.040, (0, 0, 0.150), density=450)],
        "a tall narrow bottle (Ø 36 mm, 170 mm) that tips over when pushed")
    add("spray-can", "tall-narrow", [cylinder(0.028, 0.140, (0, 0, 0.070), density=500)])
    add("can-46", "near-opening", [cylinder(0.046, 0.090, (0, 0, 0.045), density=450)],
        "a Ø 46 mm can")
    add("pill-bottle", "cylinder", [cylinder(0.030, 0.060, (0, 0, 0.030), density=500)])
    add("ball-43", "near-opening", [sphere(0.043, (0, 0, 0.0215), density=300)],
        "a Ø 43 mm ball (the issue's failure case)")
    add("rod-12", "near-10mm", [cylinder(0.012, 0.130, (0, 0, 0.006), _LYING_Y, density=900)],
        "a Ø 12 mm rod lying on the table")
    add("cylinder-lying", "lying-cylinder",
        [cylinder(0.035, 0.110, (0, 0, 0.0175), _LYING_Y, density=500)])
    add("stacked-cylinders", "cylinder", [cylinder(0.100, 0.020, (0, 0, 0.010), density=300),
                                          cylinder(0.040, 0.060, (0, 0, 0.050), density=300)],
        "the paper's Ø 40 mm column on a Ø 100 mm disc")
    # wedges
    add("wedge", "wedge", [hull(_prism([(-0.035, 0), (0.035, 0), (-0.035, 0.030)], 0.045),
                                density=600)], "a 30 mm high wedge, 45 mm wide")
    add("doorstop", "low", [hull(_prism([(-0.045, 0), (0.045, 0), (-0.045, 0.022),
                                         (-0.030, 0.022)], 0.030), density=900)],
        "a flat door wedge, 22 mm high")
    # fruit-like
    add("lemon", "curved", [ellipsoid(0.066, 0.046, 0.046, (0, 0, 0.023), density=900)])
    add("pear", "curved", [sphere(0.048, (0, 0, 0.024), density=900),
                           sphere(0.032, (0, 0, 0.054), density=900),
                           cylinder(0.005, 0.012, (0, 0, 0.074), density=900)])
    add("plum", "curved", [sphere(0.038, (0, 0, 0.019), density=900)])
    add("banana", "curved", _arc_capsules(0.10, 0.030, 80.0, 4, 900),
        "four capsules along an arc, 30 mm thick, lying")
    # handles and tools
    add("mug", "handle", _mug(), "a Ø 70 mm mug with a 5 mm wall and a handle")
    add("mallet", "heavy-head", [
        cylinder(0.022, 0.140, (0, -0.020, 0.020), _LYING_Y, density=600),
        cylinder(0.040, 0.070, (0, 0.070, 0.020), _LYING_X, density=2500)],
        "a wooden handle with a heavy head: the centre of mass sits by the head")
    add("screwdriver", "tool", [
        hull(_hexagon_prism_y(0.028, 0.090), (0, -0.035, 0), density=700),
        cylinder(0.007, 0.090, (0, 0.055, 0.014), _LYING_Y, density=7800)],
        "a hexagonal handle and a steel shaft, lying")
    add("drill", "tool", [
        box(0.060, 0.075, 0.025, (0, 0, 0.0125), density=1800),
        box(0.032, 0.042, 0.085, (0, 0, 0.0675), density=700),
        cylinder(0.044, 0.130, (0.030, 0, 0.132), _LYING_X, density=900)],
        "a battery drill: battery base, grip, motor body on top; top-heavy")
    add("pan", "handle", [cylinder(0.090, 0.025, (0, 0, 0.0125), density=400),
                          box(0.110, 0.022, 0.012, (0.095, 0, 0.016), density=700)],
        "a small pan: a disc too wide for the hand and a low handle")
    # L, T, cross
    add("L-shape", "L/T", [box(0.030, 0.100, 0.040, (0, 0, 0.020), density=500),
                           box(0.060, 0.030, 0.040, (0.045, 0.035, 0.020), density=500)])
    add("T-shape", "L/T", [box(0.100, 0.025, 0.050, (0, 0.035, 0.025), density=500),
                           box(0.025, 0.070, 0.050, (0, -0.0125, 0.025), density=500)])
    add("cross", "L/T", [box(0.100, 0.028, 0.030, (0, 0, 0.015), density=500),
                         box(0.028, 0.100, 0.030, (0, 0, 0.015), density=500)])
    return o


OBJECTS: dict[str, PhysObject] = {obj.name: obj for obj in _objects()}
"""Every object of the set, by name (object frame: rest pose on z = 0)."""

CATEGORIES: dict[str, tuple[str, ...]] = {}
for _obj in OBJECTS.values():
    CATEGORIES.setdefault(_obj.category, ())
    CATEGORIES[_obj.category] += (_obj.name,)


def object_mjcf(obj: PhysObject, name: str | None = None, pos: ArrayLike = (0.0, 0.0, 0.0),
                quat: ArrayLike = IDENTITY, friction: float = 0.5, free: bool = True,
                rgba: str = "0.8 0.55 0.3 1") -> Mjcf:
    """``obj`` as an MJCF body named ``name`` (default: the object's) at ``pos`` (m, world)
    turned by ``quat`` (w, x, y, z); a free joint ``<name>/free`` unless ``free`` is False.

    Geoms are named ``<name>/<k>``, contact ``condim`` 4 (sliding and torsional friction
    ``friction``), densities from the parts.
    """
    name = name or obj.name
    pos_s = " ".join(f"{float(v):.6g}" for v in np.asarray(pos, dtype=float))
    quat_s = " ".join(f"{float(v):.6g}" for v in np.asarray(quat, dtype=float))
    extra = (f'friction="{friction:g} {0.004 * friction:g} 0.0001" condim="4" '
             f'rgba="{rgba}" group="1"')
    geoms = "\n".join(p.geom_xml(f"{name}/{k}", extra) for k, p in enumerate(obj.parts))
    assets = "\n".join(a for k, p in enumerate(obj.parts) if (a := p.asset_xml(f"{name}/{k}")))
    joint = f'<freejoint name="{name}/free"/>' if free else ""
    body = f'<body name="{name}" pos="{pos_s}" quat="{quat_s}">{joint}\n{geoms}\n</body>'
    return Mjcf(assets, body)


def sample_surface(obj: PhysObject, n: int, *, seed: int = 0, pose: ArrayLike | None = None,
                   visible_from: ArrayLike | None = None) -> OrientedCloud:
    """About ``n`` points uniform by area on the object's outer surface, outward normals.

    Object frame, or the world frame when ``pose`` (4×4 world_from_object) is given.
    Samples of a part that lie inside another part are dropped (the union's outer surface).
    ``visible_from``: camera positions (K×3, world frame) — keep only the points that some
    camera sees (facing it, nothing in between, the table z = 0 included); see
    :func:`sim_stubs.physics.view.visible`.
    """
    rng = np.random.default_rng(seed)
    areas = np.array([p.area() for p in obj.parts])
    counts = rng.multinomial(int(n * 1.3) + 8, areas / areas.sum())
    pts, nrm = [], []
    for k, (part, m) in enumerate(zip(obj.parts, counts, strict=True)):
        if m == 0:
            continue
        p, q = part.to_object(*part.sample_local(int(m), rng))
        outside = np.ones(len(p), dtype=bool)
        for j, other in enumerate(obj.parts):
            if j != k:
                outside &= ~other.contains_local(other.to_local(p), 1e-5)
        pts.append(p[outside])
        nrm.append(q[outside])
    points, normals = np.concatenate(pts), np.concatenate(nrm)
    pick = rng.permutation(len(points))[:n]
    points, normals = points[pick], normals[pick]
    if pose is not None:
        t = np.asarray(pose, dtype=float)
        points, normals = points @ t[:3, :3].T + t[:3, 3], normals @ t[:3, :3].T
    if visible_from is not None:
        from sim_stubs.physics.view import visible

        seen = visible(obj, np.eye(4) if pose is None else pose, points, normals,
                       np.asarray(visible_from, dtype=float))
        points, normals = points[seen], normals[seen]
    return OrientedCloud(points, normals)
