"""Pictures of a plan: the voxel model with the best grasps' fingers and palm as boxes.

Matplotlib's Agg backend, so it works on a headless robot computer. Millimetres on the axes
(a picture is for a person); the geometry drawn is exactly the planner's hand model.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from grasp.config import HandGeometry  # noqa: E402
from grasp.hand import hand_boxes  # noqa: E402
from grasp.planner import PlanResult  # noqa: E402

_FACES = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]


def _box(lo: NDArray, hi: NDArray, pose: NDArray) -> list[NDArray]:
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    world = corners @ pose[:3, :3].T + pose[:3, 3]
    return [world[list(f)] for f in _FACES]


def _boxes(width: float, hand: HandGeometry) -> list[tuple[NDArray, NDArray]]:
    """Fingers (closed at ``width``) and palm in the grasp frame: grasp.hand's boxes."""
    return [(b.lo[0], b.hi[0]) for b in hand_boxes(hand, width)]


def _finish_view(ax, lo: NDArray, hi: NDArray, table: float | None, elev: float,
                 azim: float) -> None:
    """The table (m) as a grey plane, equal axes (mm) around [lo, hi], the view angles."""
    if table is not None:
        xx, yy = np.meshgrid([lo[0], hi[0]], [lo[1], hi[1]])
        ax.plot_surface(xx, yy, np.full_like(xx, table * 1000.0), color="0.7", alpha=0.3)
    span, mid = (hi - lo).max() / 2, (hi + lo) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x mm")
    ax.set_ylabel("y mm")
    ax.set_zlabel("z mm")


def _voxel_faces(centres: NDArray, size: float) -> list[NDArray]:
    faces = []
    eye = np.eye(4)
    for c in centres:
        eye[:3, 3] = c
        faces += _box(np.full(3, -size / 2), np.full(3, size / 2), eye)
    return faces


def render_plan(result: PlanResult, path: str | os.PathLike[str], *, show: int = 3,
                hand: HandGeometry | None = None, table: float | None = None) -> None:
    """Write a PNG: two views of the surface voxels and the ``show`` best grasps."""
    hand = hand or HandGeometry()
    model = result.model
    mm = 1000.0
    fig = plt.figure(figsize=(12, 6), dpi=100)
    colours = ["tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink"]
    for k, (elev, azim) in enumerate(((25, -60), (5, 0))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        faces = _voxel_faces(model.surface_centres * mm, model.voxel_size * mm)
        shade = np.repeat((model.surface_normals @ np.array([0.3, -0.5, 0.8]) + 1.5) / 2.5, 6)
        colour = plt.cm.Blues(0.35 + 0.5 * shade)
        colour[:, 3] = 0.55  # see the fingers through the object
        ax.add_collection3d(Poly3DCollection(faces, facecolors=colour,
                                             edgecolors=(0, 0, 0, 0.08), linewidths=0.2))
        lo = model.surface_centres.min(axis=0) * mm - 40
        hi = model.surface_centres.max(axis=0) * mm + 40
        for i, g in enumerate(result.grasps[:show]):
            pose = g.pose.copy()
            pose[:3, 3] *= mm
            polys = []
            for blo, bhi in _boxes(g.width, hand):
                polys += _box(blo * mm, bhi * mm, pose)
            c = colours[i % len(colours)]
            ax.add_collection3d(Poly3DCollection(polys, facecolors=c, alpha=0.35 if i else 0.6,
                                                 edgecolors=c, linewidths=0.5))
            every = np.concatenate(polys)
            lo, hi = np.minimum(lo, every.min(axis=0)), np.maximum(hi, every.max(axis=0))
        _finish_view(ax, lo, hi, table, elev, azim)
    best = result.grasps[0] if result.grasps else None
    title = (f"{model.voxels} surface voxels, {result.feasible} feasible; "
             f"best F = {best.score:.3g} "
             f"(S = {best.contacts}, width {best.width * mm:.1f} mm)" if best
             else f"no feasible grasp: {result.reason}")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def render_grasp(cloud, model, pose: NDArray | None, width: float | None,
                 path: str | os.PathLike[str], *, hand: HandGeometry | None = None,
                 table: float | None = None, title: str = "") -> None:
    """Write a PNG of one grasp (or none): the cloud's points, the voxel model when given,
    the hand's boxes at ``pose`` (grasp frame, m) closed to ``width``; two views."""
    hand = hand or HandGeometry()
    mm = 1000.0
    fig = plt.figure(figsize=(12, 6), dpi=90)
    pts = cloud.points[:: max(1, len(cloud) // 3000)] * mm
    for k, (elev, azim) in enumerate(((25, -60), (5, 0))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.5, c="0.4", alpha=0.5)
        if model is not None and model.voxels:
            faces = _voxel_faces(model.surface_centres * mm, model.voxel_size * mm)
            ax.add_collection3d(Poly3DCollection(faces, facecolors=(0.2, 0.4, 0.8, 0.25),
                                                 edgecolors=(0, 0, 0, 0.05), linewidths=0.2))
        lo, hi = pts.min(axis=0) - 30, pts.max(axis=0) + 30
        if pose is not None:
            scaled = np.array(pose, dtype=float)
            scaled[:3, 3] *= mm
            polys = []
            for blo, bhi in _boxes(float(width), hand):
                polys += _box(blo * mm, bhi * mm, scaled)
            ax.add_collection3d(Poly3DCollection(polys, facecolors="tab:red", alpha=0.4,
                                                 edgecolors="tab:red", linewidths=0.5))
            every = np.concatenate(polys)
            lo, hi = np.minimum(lo, every.min(axis=0)), np.maximum(hi, every.max(axis=0))
        _finish_view(ax, lo, hi, table, elev, azim)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
