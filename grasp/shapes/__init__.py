"""The seed paper's test shapes as oriented clouds (docs/method.md §4), and its noise model.

Frame: the cloud's own, standing on the table z = 0, long side along y, centred on the z
axis; normals point out of the object. Sizes (m): box 0.030 (x) × 0.120 (y) × 0.060 (z);
notched box = the box with a notch 0.020 along y × 0.025 deep through its top at the
middle; ellipsoid with semi-axes 0.015 × 0.025 × 0.020; sphere Ø 0.035; cylinders = a
Ø 0.100 × 0.020 disc under a Ø 0.040 × 0.060 column. Points are spread uniformly over the
surface area (deterministic for a seed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import OrientedCloud

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Patch:
    """A planar rectangle ``origin + s·u + t·v`` (s, t in [0, 1]) with outward normal."""

    origin: tuple[float, float, float]
    u: tuple[float, float, float]
    v: tuple[float, float, float]
    normal: tuple[float, float, float]

    @property
    def area(self) -> float:
        return float(np.linalg.norm(np.cross(self.u, self.v)))


def _box_patches(x0, x1, y0, y1, z0, z1) -> list[Patch]:
    dx, dy, dz = x1 - x0, y1 - y0, z1 - z0
    return [
        Patch((x0, y0, z0), (0, dy, 0), (0, 0, dz), (-1, 0, 0)),
        Patch((x1, y0, z0), (0, dy, 0), (0, 0, dz), (1, 0, 0)),
        Patch((x0, y0, z0), (dx, 0, 0), (0, 0, dz), (0, -1, 0)),
        Patch((x0, y1, z0), (dx, 0, 0), (0, 0, dz), (0, 1, 0)),
        Patch((x0, y0, z0), (dx, 0, 0), (0, dy, 0), (0, 0, -1)),
        Patch((x0, y0, z1), (dx, 0, 0), (0, dy, 0), (0, 0, 1)),
    ]


def _sample_patches(patches: list[Patch], n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    areas = np.array([p.area for p in patches])
    which = rng.choice(len(patches), size=n, p=areas / areas.sum())
    origin = np.array([p.origin for p in patches])[which]
    u = np.array([p.u for p in patches])[which]
    v = np.array([p.v for p in patches])[which]
    st = rng.random((n, 2))
    points = origin + st[:, :1] * u + st[:, 1:] * v
    normals = np.array([p.normal for p in patches], dtype=np.float64)[which]
    return points, normals


BOX = (0.030, 0.120, 0.060)
NOTCH = (0.020, 0.025)  # along y, depth from the top


def box_patches() -> list[Patch]:
    sx, sy, sz = BOX
    return _box_patches(-sx / 2, sx / 2, -sy / 2, sy / 2, 0.0, sz)


def notched_box_patches() -> list[Patch]:
    sx, sy, sz = BOX
    w, depth = NOTCH
    x0, x1, y0, y1, floor = -sx / 2, sx / 2, -sy / 2, sy / 2, sz - depth
    patches = []
    for xs, n in ((x0, (-1, 0, 0)), (x1, (1, 0, 0))):  # sides: full below the floor, two pillars
        patches.append(Patch((xs, y0, 0), (0, sy, 0), (0, 0, floor), n))
        patches.append(Patch((xs, y0, floor), (0, sy / 2 - w / 2, 0), (0, 0, depth), n))
        patches.append(Patch((xs, w / 2, floor), (0, sy / 2 - w / 2, 0), (0, 0, depth), n))
    patches += [
        Patch((x0, y0, 0), (sx, 0, 0), (0, 0, sz), (0, -1, 0)),
        Patch((x0, y1, 0), (sx, 0, 0), (0, 0, sz), (0, 1, 0)),
        Patch((x0, y0, 0), (sx, 0, 0), (0, sy, 0), (0, 0, -1)),
        Patch((x0, y0, sz), (sx, 0, 0), (0, sy / 2 - w / 2, 0), (0, 0, 1)),
        Patch((x0, w / 2, sz), (sx, 0, 0), (0, sy / 2 - w / 2, 0), (0, 0, 1)),
        Patch((x0, -w / 2, floor), (sx, 0, 0), (0, w, 0), (0, 0, 1)),
        Patch((x0, -w / 2, floor), (sx, 0, 0), (0, 0, depth), (0, 1, 0)),
        Patch((x0, w / 2, floor), (sx, 0, 0), (0, 0, depth), (0, -1, 0)),
    ]
    return patches


def _ellipsoid(n: int, axes: tuple[float, float, float], rng: np.random.Generator):
    """Uniform by area: directions on the sphere, mapped, thinned by the area element."""
    a = np.asarray(axes)
    out_p, out_n, have = [], [], 0
    while have < n:
        u = rng.normal(size=(2 * n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        element = np.linalg.norm(u / a, axis=1) * a.prod()
        keep = rng.random(2 * n) * (a.prod() / a.min()) < element
        p = u[keep] * a
        normal = p / a**2
        out_p.append(p)
        out_n.append(normal / np.linalg.norm(normal, axis=1, keepdims=True))
        have += int(keep.sum())
    points, normals = np.concatenate(out_p)[:n], np.concatenate(out_n)[:n]
    return points + np.array([0.0, 0.0, a[2]]), normals


def _cylinder_side(n, radius, z0, z1, rng):
    phi = rng.random(n) * 2 * np.pi
    z = z0 + rng.random(n) * (z1 - z0)
    normals = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
    return np.column_stack([radius * normals[:, :2], z]), normals


def _annulus(n, r0, r1, z, up, rng):
    phi = rng.random(n) * 2 * np.pi
    r = np.sqrt(r0**2 + rng.random(n) * (r1**2 - r0**2))
    points = np.column_stack([r * np.cos(phi), r * np.sin(phi), np.full(n, z)])
    normals = np.tile([0.0, 0.0, 1.0 if up else -1.0], (n, 1))
    return points, normals


def _cylinders(n: int, rng: np.random.Generator, bottom: bool) -> tuple[Array, Array]:
    r_disc, h_disc, r_col, h_col = 0.050, 0.020, 0.020, 0.060
    top = h_disc + h_col
    parts: list[tuple[float, Callable[[int], tuple[Array, Array]]]] = [
        (2 * np.pi * r_disc * h_disc, lambda k: _cylinder_side(k, r_disc, 0.0, h_disc, rng)),
        (np.pi * (r_disc**2 - r_col**2), lambda k: _annulus(k, r_col, r_disc, h_disc, True, rng)),
        (2 * np.pi * r_col * h_col, lambda k: _cylinder_side(k, r_col, h_disc, top, rng)),
        (np.pi * r_col**2, lambda k: _annulus(k, 0.0, r_col, top, True, rng)),
    ]
    if bottom:
        parts.append((np.pi * r_disc**2, lambda k: _annulus(k, 0.0, r_disc, 0.0, False, rng)))
    areas = np.array([a for a, _ in parts])
    counts = rng.multinomial(n, areas / areas.sum())
    sampled = [make(int(k)) for (_, make), k in zip(parts, counts, strict=True) if k]
    return np.concatenate([p for p, _ in sampled]), np.concatenate([q for _, q in sampled])


DEFAULT_POINTS = {
    "box": 8400, "notched-box": 8400, "ellipsoid": 10000, "sphere": 10000, "cylinders": 21600,
}
SHAPES = tuple(DEFAULT_POINTS)


def make_shape(
    name: str, points: int | None = None, *, seed: int = 0, bottom: bool = True,
    noise: str = "none",
) -> OrientedCloud:
    """The named shape as an oriented cloud of ``points`` points (default: Table 1's).

    ``bottom=False`` leaves out the surface standing on the table, as a robot's cameras see
    it (flat bottoms; for the round shapes, the part facing steeply down near the table).
    ``noise="paper"`` adds the paper's noise (:func:`paper_noise`).
    """
    if name not in DEFAULT_POINTS:
        raise ValueError(f"unknown shape {name!r}: choose one of {', '.join(SHAPES)}")
    if noise not in ("none", "paper"):
        raise ValueError(f"unknown noise {noise!r}: choose 'none' or 'paper'")
    n = DEFAULT_POINTS[name] if points is None else int(points)
    if n < 1:
        raise ValueError("points must be positive")
    rng = np.random.default_rng(seed)
    if name in ("box", "notched-box"):
        patches = box_patches() if name == "box" else notched_box_patches()
        if not bottom:
            patches = [p for p in patches if p.normal != (0, 0, -1)]
        p, q = _sample_patches(patches, n, rng)
    elif name == "cylinders":
        p, q = _cylinders(n, rng, bottom)
    else:
        axes = (0.015, 0.025, 0.020) if name == "ellipsoid" else (0.0175,) * 3
        p, q = _ellipsoid(n if bottom else int(n * 1.25), axes, rng)
        if not bottom:
            seen = ~((q[:, 2] < -0.5) & (p[:, 2] < axes[2]))
            p, q = p[seen][:n], q[seen][:n]
    if noise == "paper":
        p, q = paper_noise(p, q, rng)
    return OrientedCloud(p, q)


def paper_noise(
    points: Array, normals: Array, rng: np.random.Generator,
    position_sigma: float = 0.002, position_limit: float = 0.005,
    angle_sigma: float = np.radians(4.0), angle_limit: float = np.radians(10.0),
) -> tuple[Array, Array]:
    """docs/method.md §4's reading of "2.5σ = 5 mm, 2.5σ = 10°", truncated at the limits.

    Each position coordinate gets N(0, σ) truncated at ±limit; each normal is turned about
    a random axis perpendicular to it by |N(0, σ_angle)| truncated at the angle limit.
    """
    n = len(points)
    offset = _truncated_normal(rng, position_sigma, position_limit, (n, 3))
    angle = np.abs(_truncated_normal(rng, angle_sigma, angle_limit, n))
    helper = rng.normal(size=(n, 3))
    axis = np.cross(normals, helper)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    turned = normals * np.cos(angle)[:, None] + np.cross(axis, normals) * np.sin(angle)[:, None]
    return points + offset, turned


def _truncated_normal(rng: np.random.Generator, sigma: float, limit: float, shape) -> Array:
    """N(0, σ) conditioned on |value| ≤ limit: draws outside are drawn again."""
    values = rng.normal(0.0, sigma, size=shape)
    out = np.abs(values) > limit
    while out.any():
        values[out] = rng.normal(0.0, sigma, size=int(out.sum()))
        out = np.abs(values) > limit
    return values
