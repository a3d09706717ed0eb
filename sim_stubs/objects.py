"""Built-in objects of the rendered world, as textured triangle meshes with ground truth.

Conventions
-----------
- World frame REP-103, metres; every built-in object stands on the table plane z = 0
  with its footprint centred on the origin (the paper's box: 30 mm along x, 120 mm along
  y, 60 mm tall).
- Triangles are counter-clockwise seen from outside: face normals point out of the object.
- ``uv`` are texture coordinates in [0, 1]² of the object's texture atlas, with v = 0 at
  the top row of the image (MuJoCo's convention for mesh texture coordinates).

The meshes are what MuJoCo draws, so :meth:`ObjectMesh.surface` (area-uniform samples of
the same triangles with their face normals) is the exact ground truth of a rendering.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import OrientedCloud

BUILTIN_OBJECTS = ("box", "container", "cylinder", "mug", "big_box", "flat_box", "tall",
                   "bowl", "fruit", "pan", "bracket")
"""Names accepted by :func:`builtin_object` (the first four are the original test objects;
the others widen the perception benchmark: faces meeting the table, thin handles, curved
and concave bodies, a tall narrow and a low flat object)."""

Part = tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]
"""One piece of a mesh: vertices V×3 (m), faces F×3, uv V×2 in [0, 1]² of its own tile."""


@dataclass(frozen=True, eq=False)
class ObjectMesh:
    """A triangle mesh: ``vertices`` V×3 (m, world frame), ``faces`` F×3 vertex indices
    (counter-clockwise from outside), ``uv`` V×2 texture coordinates in [0, 1]²."""

    name: str
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    uv: NDArray[np.float64]

    def face_normals(self) -> NDArray[np.float64]:
        """Outward unit normal of every face (F×3)."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def face_areas(self) -> NDArray[np.float64]:
        """Area of every face (m², F)."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def surface(self, count: int = 20000, seed: int = 0, min_z: float | None = None
                ) -> OrientedCloud:
        """``count`` points sampled uniformly by area on the surface with outward normals,
        world frame (m). ``min_z`` drops faces lying entirely below it (e.g. pass 1e-4 to
        leave out the face standing on the table)."""
        areas = self.face_areas()
        keep = np.ones(len(areas), bool)
        if min_z is not None:
            keep = self.vertices[self.faces][..., 2].max(axis=1) > min_z
        weights = np.where(keep, areas, 0.0)
        rng = np.random.default_rng(seed)
        face = rng.choice(len(areas), size=count, p=weights / weights.sum())
        r1, r2 = rng.random(count), rng.random(count)
        s = np.sqrt(r1)
        a, b, c = (self.vertices[self.faces[face, i]] for i in range(3))
        points = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
        return OrientedCloud(points, self.face_normals()[face])

    def signed_volume(self) -> float:
        """Enclosed volume (m³); positive when the faces are oriented outward."""
        a, b, c = (self.vertices[self.faces[:, i]] for i in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@dataclass
class _Builder:
    """Collects mesh parts, each with its own tile of a square texture atlas."""

    tiles: int
    vertices: list[NDArray[np.float64]]
    faces: list[NDArray[np.int64]]
    uv: list[NDArray[np.float64]]

    def add(self, vertices: NDArray[np.float64], faces: NDArray[np.int64],
            uv: NDArray[np.float64]) -> None:
        index = len(self.uv)
        row, col = divmod(index, self.tiles)
        if row >= self.tiles:
            raise ValueError("texture atlas is full")
        margin = 0.02
        uv_tile = (margin + uv * (1 - 2 * margin) + np.array([col, row])) / self.tiles
        offset = sum(len(v) for v in self.vertices)
        self.vertices.append(vertices)
        self.faces.append(faces + offset)
        self.uv.append(uv_tile)

    def build(self, name: str) -> ObjectMesh:
        mesh = ObjectMesh(name, np.concatenate(self.vertices), np.concatenate(self.faces),
                          np.concatenate(self.uv))
        area = mesh.face_areas()
        return ObjectMesh(name, mesh.vertices, mesh.faces[area > 1e-12], mesh.uv)


def _grid_faces(rows: int, cols: int) -> NDArray[np.int64]:
    """Two triangles per cell of a rows×cols vertex grid (row-major)."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    i = (r * cols + c).ravel()
    return np.concatenate([np.stack([i, i + 1, i + cols + 1], 1),
                           np.stack([i, i + cols + 1, i + cols], 1)])


def box_mesh(size_x: float, size_y: float, size_z: float, name: str = "box",
             z0: float = 0.0) -> ObjectMesh:
    """An axis-aligned box standing on z = z0, centred on the z axis; one atlas tile per face."""
    builder = _Builder(3, [], [], [])
    for part in _box_parts((size_x, size_y, size_z), (0.0, 0.0, z0 + size_z / 2)):
        builder.add(*part)
    return builder.build(name)


def _assemble(name: str, parts: list[Part]) -> ObjectMesh:
    """One mesh of several (possibly overlapping) parts, each on its own atlas tile."""
    tiles = int(np.ceil(np.sqrt(len(parts))))
    builder = _Builder(tiles, [], [], [])
    for part in parts:
        builder.add(*part)
    return builder.build(name)


def _box_parts(size: tuple[float, float, float], centre: tuple[float, float, float]
               ) -> list[Part]:
    """The six faces of an axis-aligned box of ``size`` (m) around ``centre`` (m)."""
    parts = []
    h = np.asarray(size, dtype=np.float64) / 2
    centre = np.asarray(centre, dtype=np.float64)
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u_axis = np.zeros(3)
            u_axis[(axis + 1) % 3] = 1.0
            v_axis = np.cross(n, u_axis)
            corners = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], float)
            verts = (centre + n * h[axis] + corners[:, :1] * u_axis * h
                     + corners[:, 1:] * v_axis * h)
            uv = (corners + 1) / 2
            parts.append((verts, _grid_faces(2, 2), uv))
    return parts


def revolved_mesh(profile: NDArray[np.float64], name: str, segments: int = 96,
                  extra: list[tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]]
                  | None = None) -> ObjectMesh:
    """The surface of revolution about z of a (radius, z) polyline, m.

    The profile runs so that the outside is on its right when walking along it in the
    (r, z) half-plane, e.g. bottom centre → outer wall upwards → top centre.
    """
    builder = _Builder(2, [], [], [])
    builder.add(*_revolved_part(profile, segments))
    for part in extra or []:
        builder.add(*part)
    return builder.build(name)


def _revolved_part(profile: NDArray[np.float64], segments: int = 96,
                   centre: tuple[float, float] = (0.0, 0.0)) -> Part:
    """The surface of revolution of a (radius, z) profile about a vertical axis through
    ``centre`` (x, y, m); the profile runs as in :func:`revolved_mesh`."""
    profile = np.asarray(profile, dtype=np.float64)
    angles = np.linspace(0.0, 2 * np.pi, segments + 1)
    r, z = profile[:, 0][:, None], profile[:, 1][:, None]
    verts = np.stack([r * np.cos(angles), r * np.sin(angles),
                      np.broadcast_to(z, (len(r), segments + 1))], -1)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(profile, axis=0), axis=1))])
    u, v = np.meshgrid(angles / (2 * np.pi), arc / arc[-1])
    faces = _grid_faces(len(profile), segments + 1)
    verts = verts.reshape(-1, 3) + [centre[0], centre[1], 0.0]
    return verts, faces, np.stack([u.ravel(), v.ravel()], 1)


def _fruit_profile(height: float = 0.085, radius: float = 0.040, taper: float = 0.3,
                   samples: int = 40) -> NDArray[np.float64]:
    """A pear-like body: a sphere of ``radius`` cut flat at the table, narrowing by
    ``taper`` towards its top, ``height`` tall (m)."""
    centre = height - radius
    z = np.linspace(0.0, height, samples)
    r = np.sqrt(np.clip(radius**2 - (z - centre) ** 2, 0.0, None)) * (1 - taper * z / height)
    r[-1] = 0.0
    return np.concatenate([[[0.0, 0.0]], np.stack([r, z], 1)])


def _handle(centre_x: float, z_low: float, z_high: float, reach: float, tube: float,
            segments: int = 48, around: int = 24
            ) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """A mug handle: a tube of radius ``tube`` along a half-ellipse in the xz plane that
    bulges ``reach`` beyond x = centre_x between z_low and z_high (ends sunk in the wall)."""
    t = np.linspace(-np.pi / 2, np.pi / 2, segments)
    mid, half = (z_low + z_high) / 2, (z_high - z_low) / 2
    path = np.stack([centre_x + reach * np.cos(t), 0 * t, mid + half * np.sin(t)], 1)
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    binormal = np.array([0.0, 1.0, 0.0])
    normal = np.cross(binormal, tangent)
    phi = np.linspace(0, 2 * np.pi, around + 1)
    ring = (np.cos(phi)[None, :, None] * normal[:, None, :]
            + np.sin(phi)[None, :, None] * binormal[None, None, :])
    verts = (path[:, None, :] + tube * ring).reshape(-1, 3)
    u, v = np.meshgrid(phi / (2 * np.pi), np.linspace(0, 1, segments))
    faces = _grid_faces(segments, around + 1)
    return verts, faces, np.stack([u.ravel(), v.ravel()], 1)


def builtin_object(name: str) -> ObjectMesh:
    """One of :data:`BUILTIN_OBJECTS`, standing on z = 0:

    - ``box``: the paper's 30 (x) × 120 (y) × 60 (z) mm box.
    - ``container``: a bottle-like plastic container 90 mm tall, Ø 40 mm at its widest.
    - ``cylinder``: Ø 50 × 100 mm.
    - ``mug``: Ø 80 × 90 mm, open, 4 mm walls, with a handle along +x.
    - ``big_box``: 80 × 60 × 45 mm, large faces meeting the table in straight edges.
    - ``flat_box``: 90 × 65 × 18 mm, low and flat.
    - ``tall``: Ø 32 × 150 mm, tall and narrow.
    - ``bowl``: Ø 100 × 45 mm, open, concave inside, 4 mm rim.
    - ``fruit``: a pear-like curved body, Ø 80 mm, 85 mm tall, flat where it stands.
    - ``pan``: a Ø 80 × 25 mm pot with a thin 70 × 10 × 8 mm handle along +x, 12 mm above
      the table.
    - ``bracket``: an L: a 90 × 40 × 12 mm foot with a 12 × 40 × 70 mm upright at one end
      (a concave inner corner).
    """
    if name == "box":
        return box_mesh(0.030, 0.120, 0.060, name)
    if name == "container":
        profile = [(0, 0), (0.020, 0), (0.020, 0.060), (0.016, 0.072), (0.011, 0.076),
                   (0.011, 0.090), (0, 0.090)]
        return revolved_mesh(np.array(profile), name)
    if name == "cylinder":
        return revolved_mesh(np.array([(0, 0), (0.025, 0), (0.025, 0.100), (0, 0.100)]), name)
    if name == "mug":
        profile = [(0, 0), (0.040, 0), (0.040, 0.090), (0.036, 0.090), (0.036, 0.006),
                   (0, 0.006)]
        handle = _handle(0.038, 0.020, 0.075, 0.030, 0.006)
        return revolved_mesh(np.array(profile), name, extra=[handle])
    if name == "big_box":
        return box_mesh(0.080, 0.060, 0.045, name)
    if name == "flat_box":
        return box_mesh(0.090, 0.065, 0.018, name)
    if name == "tall":
        return revolved_mesh(np.array([(0, 0), (0.016, 0), (0.016, 0.150), (0, 0.150)]), name)
    if name == "bowl":
        profile = [(0, 0), (0.030, 0), (0.044, 0.020), (0.050, 0.045), (0.046, 0.045),
                   (0.040, 0.022), (0.027, 0.004), (0, 0.004)]
        return revolved_mesh(np.array(profile), name)
    if name == "fruit":
        return revolved_mesh(_fruit_profile(), name)
    if name == "pan":
        pot = _revolved_part(np.array([(0, 0), (0.040, 0), (0.040, 0.025), (0, 0.025)]))
        return _assemble(name, [pot, *_box_parts((0.075, 0.010, 0.008), (0.0725, 0.0, 0.016))])
    if name == "bracket":
        return _assemble(name, [*_box_parts((0.090, 0.040, 0.012), (0.0, 0.0, 0.006)),
                                *_box_parts((0.012, 0.040, 0.070), (-0.039, 0.0, 0.035))])
    raise ValueError(f"unknown object '{name}' (built in: {', '.join(BUILTIN_OBJECTS)})")
