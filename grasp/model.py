"""The voxel model of an oriented cloud (docs/method.md §2): thin, vote, carve."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import OrientedCloud
from grasp.config import PlannerConfig
from grasp.solid import carve_solid
from grasp.thinning import thin_shell
from grasp.voxelize import vote_voxels


@dataclass(frozen=True, eq=False)
class VoxelModel:
    """Surface voxels with normals and the solid, in the cloud frame (m).

    ``surface_centres[i]`` has the outward unit normal ``surface_normals[i]``; the solid's
    voxels (surface and interior) carry the uniform mass that F2 uses.
    """

    voxel_size: float
    oriented_points: int
    thinned_points: int
    surface_centres: NDArray[np.float64]
    surface_normals: NDArray[np.float64]
    solid_centres: NDArray[np.float64]
    timing: dict[str, float]

    @property
    def voxels(self) -> int:
        return len(self.surface_centres)

    @property
    def solid_voxels(self) -> int:
        return len(self.solid_centres)


def build_model(
    cloud: OrientedCloud, config: PlannerConfig, gravity: NDArray[np.float64]
) -> VoxelModel:
    """Thin the shell, vote into voxels of ``config.voxel_size`` and carve the solid."""
    t0 = time.perf_counter()
    points, normals = thin_shell(
        cloud.points, cloud.normals, config.thinning_diameter, config.thinning_half_length
    )
    t1 = time.perf_counter()
    surface = vote_voxels(points, normals, config.voxel_size)
    t2 = time.perf_counter()
    solid_ijk = carve_solid(surface, gravity) if len(surface.ijk) else surface.ijk
    t3 = time.perf_counter()
    solid_centres = surface.origin + (solid_ijk + 0.5) * surface.size
    return VoxelModel(
        voxel_size=config.voxel_size,
        oriented_points=len(cloud),
        thinned_points=len(points),
        surface_centres=surface.centres,
        surface_normals=surface.normals,
        solid_centres=solid_centres,
        timing={"thin_s": t1 - t0, "voxelize_s": t2 - t1, "carve_s": t3 - t2},
    )
