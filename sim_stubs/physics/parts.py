"""Convex parts with mass: the building blocks of the physics object set.

Every part is a MuJoCo primitive (box, cylinder, capsule, ellipsoid, sphere) or a convex
mesh, placed in its object's frame by ``pos`` (m) and the rotation ``quat`` (w, x, y, z),
with a ``density`` (kg/m³). Each part can

- write itself as an MJCF ``<geom>`` (:meth:`Part.geom_xml`, plus ``<mesh>`` assets for hulls),
- sample its own surface uniformly by area with outward unit normals (object frame, m),
- say which points (object frame) lie strictly inside it, so that an object, a union of
  parts, keeps only the samples on its outer surface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def quat_about(axis: str, angle: float) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a turn by ``angle`` rad about the x, y or z axis."""
    half = 0.5 * angle
    v = [0.0, 0.0, 0.0]
    v["xyz".index(axis)] = math.sin(half)
    return (math.cos(half), *v)


def quat_matrix(q: tuple[float, float, float, float] | Array) -> Array:
    """3×3 rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


@dataclass(frozen=True)
class Part:
    """One convex part. ``kind``: box | cylinder | capsule | ellipsoid | sphere | hull.

    ``size`` follows MuJoCo: box half-sizes (3), cylinder/capsule (radius, half-length along
    the part's z), ellipsoid radii (3), sphere (radius,); for a hull ``vertices`` (m, part
    frame) and ``size`` unused.
    """

    kind: str
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = IDENTITY
    density: float = 700.0
    vertices: tuple[tuple[float, float, float], ...] = ()

    @property
    def rotation(self) -> Array:
        return quat_matrix(self.quat)

    # --- MJCF -------------------------------------------------------------------------
    def geom_xml(self, name: str, extra: str = "") -> str:
        """The ``<geom>`` element (object frame); a hull refers to the mesh asset ``name``."""
        placement = f'pos="{_fmt(self.pos)}" quat="{_fmt(self.quat)}"'
        if self.kind == "hull":
            return (f'<geom name="{name}" type="mesh" mesh="{name}" {placement} '
                    f'density="{self.density:g}" {extra}/>')
        return (f'<geom name="{name}" type="{self.kind}" size="{_fmt(self.size)}" {placement} '
                f'density="{self.density:g}" {extra}/>')

    def asset_xml(self, name: str) -> str:
        if self.kind != "hull":
            return ""
        flat = np.asarray(self.vertices, dtype=float).reshape(-1)
        return f'<mesh name="{name}" vertex="{_fmt(flat)}"/>'

    # --- geometry (part frame) --------------------------------------------------------
    def area(self) -> float:
        k, s = self.kind, self.size
        if k == "box":
            a, b, c = (2 * v for v in s)
            return 2 * (a * b + b * c + a * c)
        if k == "cylinder":
            return 2 * math.pi * s[0] * (2 * s[1]) + 2 * math.pi * s[0] ** 2
        if k == "capsule":
            return 2 * math.pi * s[0] * (2 * s[1]) + 4 * math.pi * s[0] ** 2
        if k == "sphere":
            return 4 * math.pi * s[0] ** 2
        if k == "ellipsoid":  # Knud Thomsen's approximation (within about 1 %)
            p = 1.6075
            a, b, c = s
            return 4 * math.pi * (((a * b) ** p + (a * c) ** p + (b * c) ** p) / 3) ** (1 / p)
        return float(_hull(self.vertices)[2].sum())

    def sample_local(self, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
        """``n`` points uniform by area on the part's surface, outward normals (part frame)."""
        k, s = self.kind, self.size
        if k == "box":
            return _sample_box(np.asarray(s), n, rng)
        if k in ("cylinder", "capsule"):
            return _sample_round(s[0], s[1], k == "capsule", n, rng)
        if k in ("sphere", "ellipsoid"):
            radii = np.full(3, s[0]) if k == "sphere" else np.asarray(s)
            return _sample_ellipsoid(radii, n, rng)
        return _sample_hull(self.vertices, n, rng)

    def contains_local(self, p: Array, eps: float) -> NDArray[np.bool_]:
        """Points (part frame) at least ``eps`` inside the part."""
        k, s = self.kind, self.size
        if k == "box":
            return (np.abs(p) < np.asarray(s) - eps).all(axis=1)
        if k == "cylinder":
            return (np.hypot(p[:, 0], p[:, 1]) < s[0] - eps) & (np.abs(p[:, 2]) < s[1] - eps)
        if k == "capsule":
            z = np.clip(p[:, 2], -s[1], s[1])
            return np.linalg.norm(p - np.column_stack([0 * z, 0 * z, z]), axis=1) < s[0] - eps
        if k in ("sphere", "ellipsoid"):
            radii = np.full(3, s[0]) if k == "sphere" else np.asarray(s)
            return np.linalg.norm(p / (radii - eps), axis=1) < 1.0
        planes = _hull(self.vertices)[1]
        return (p @ planes[:, :3].T + planes[:, 3] < -eps).all(axis=1)

    def to_local(self, p: Array) -> Array:
        return (p - np.asarray(self.pos)) @ self.rotation

    def to_object(self, p: Array, n: Array) -> tuple[Array, Array]:
        r = self.rotation
        return p @ r.T + np.asarray(self.pos), n @ r.T

    def lowest(self) -> float:
        """Lowest z of the part in the object frame (m)."""
        rng = np.random.default_rng(0)
        p, n = self.to_object(*self.sample_local(4000, rng))
        return float(p[:, 2].min())


def box(sx: float, sy: float, sz: float, at=(0.0, 0.0, 0.0), quat=IDENTITY,
        density: float = 700.0) -> Part:
    """A box of full sizes (m) centred at ``at``."""
    return Part("box", (sx / 2, sy / 2, sz / 2), tuple(at), quat, density)


def cylinder(diameter: float, length: float, at=(0.0, 0.0, 0.0), quat=IDENTITY,
             density: float = 700.0) -> Part:
    return Part("cylinder", (diameter / 2, length / 2), tuple(at), quat, density)


def capsule(diameter: float, length: float, at=(0.0, 0.0, 0.0), quat=IDENTITY,
            density: float = 700.0) -> Part:
    """``length``: of the straight middle (the whole capsule is ``length + diameter``)."""
    return Part("capsule", (diameter / 2, length / 2), tuple(at), quat, density)


def ellipsoid(dx: float, dy: float, dz: float, at=(0.0, 0.0, 0.0), quat=IDENTITY,
              density: float = 700.0) -> Part:
    return Part("ellipsoid", (dx / 2, dy / 2, dz / 2), tuple(at), quat, density)


def sphere(diameter: float, at=(0.0, 0.0, 0.0), density: float = 700.0) -> Part:
    return Part("sphere", (diameter / 2,), tuple(at), IDENTITY, density)


def hull(vertices, at=(0.0, 0.0, 0.0), quat=IDENTITY, density: float = 700.0) -> Part:
    return Part("hull", (), tuple(at), quat, density,
                tuple(tuple(float(c) for c in v) for v in vertices))


# --- samplers -------------------------------------------------------------------------------
def _sample_box(h: Array, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    areas = np.array([h[1] * h[2], h[0] * h[2], h[0] * h[1]]).repeat(2)
    face = rng.choice(6, size=n, p=areas / areas.sum())
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p = (rng.random((n, 3)) * 2 - 1) * h
    p[np.arange(n), axis] = sign * h[axis]
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    return p, normals


def _sample_round(r: float, half: float, capped_round: bool, n: int, rng: np.random.Generator
                  ) -> tuple[Array, Array]:
    side = 2 * math.pi * r * 2 * half
    cap = 4 * math.pi * r * r if capped_round else 2 * math.pi * r * r
    on_side = rng.random(n) < side / (side + cap)
    p, normals = np.zeros((n, 3)), np.zeros((n, 3))
    k = int(on_side.sum())
    phi = rng.random(k) * 2 * math.pi
    normals[on_side] = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(k)])
    p[on_side] = np.column_stack([r * np.cos(phi), r * np.sin(phi), (rng.random(k) * 2 - 1) * half])
    m = n - k
    if capped_round:
        u = rng.normal(size=(m, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        normals[~on_side] = u
        p[~on_side] = r * u + np.column_stack([0 * u[:, 0], 0 * u[:, 0], np.sign(u[:, 2]) * half])
    else:
        phi = rng.random(m) * 2 * math.pi
        rad = r * np.sqrt(rng.random(m))
        top = np.where(rng.random(m) < 0.5, 1.0, -1.0)
        p[~on_side] = np.column_stack([rad * np.cos(phi), rad * np.sin(phi), top * half])
        normals[~on_side] = np.column_stack([0 * top, 0 * top, top])
    return p, normals


def _sample_ellipsoid(a: Array, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    out_p, out_n, have = [], [], 0
    while have < n:
        u = rng.normal(size=(2 * n + 16, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        element = np.linalg.norm(u / a, axis=1) * a.prod()  # area element of the map u → a·u
        keep = rng.random(len(u)) * (a.prod() / a.min()) < element
        p = u[keep] * a
        normal = p / a**2
        out_p.append(p)
        out_n.append(normal / np.linalg.norm(normal, axis=1, keepdims=True))
        have += int(keep.sum())
    return np.concatenate(out_p)[:n], np.concatenate(out_n)[:n]


_HULLS: dict[tuple, tuple[Array, Array, Array]] = {}


def _hull(vertices) -> tuple[Array, Array, Array]:
    """(triangles T×3×3, outward planes F×4 as n·p + d, triangle areas T) of a convex hull."""
    key = tuple(vertices)
    if key not in _HULLS:
        from scipy.spatial import ConvexHull

        pts = np.asarray(vertices, dtype=float)
        h = ConvexHull(pts)
        tri = pts[h.simplices]
        centre = pts.mean(axis=0)
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        flip = np.einsum("ij,ij->i", normal, tri[:, 0] - centre) < 0
        tri[flip] = tri[flip][:, ::-1]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        _HULLS[key] = (tri, h.equations, area)
    return _HULLS[key]


def _sample_hull(vertices, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    tri, _, area = _hull(vertices)
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    a, b, c = tri[face, 0], tri[face, 1], tri[face, 2]
    p = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
    normal = np.cross(b - a, c - a)
    return p, normal / np.linalg.norm(normal, axis=1, keepdims=True)
