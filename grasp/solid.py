"""The object's volume by carving the exterior (METHOD.md §2.3).

The surface voxels are placed in the grid of their bounding box, padded; the
exterior is flood-filled (6-connected) from the padding; what the fill does not reach,
surface plus interior, is the solid. A reconstructed shell is open on the face that stands
on the table and has small holes, and a plain fill would leak into it. So the fill runs
against a closed shell: the support plane (the layer just below the lowest surface
voxels along gravity: the object stands there) is a wall, and the surface is dilated by one voxel. The fill is then
grown back by one voxel outside the true surface, so the dilation does not fatten the solid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from grasp.voxelize import SurfaceVoxels

_SIX = ndimage.generate_binary_structure(3, 1)


def carve_solid(
    surface: SurfaceVoxels,
    gravity: NDArray[np.float64],
) -> NDArray[np.int64]:
    """Indices (S×3, lattice of ``surface``) of the solid: surface and interior voxels.

    ``gravity`` is a unit vector in the cloud frame; the support wall lies across the
    lattice axis closest to it, just below the lowest surface layer: an object stands on
    its table, so in the lattice the table and the lowest surface layer coincide.
    """
    ijk = surface.ijk
    pad = 2  # one for the dilated shell, one for the fill to run around it
    lo = ijk.min(axis=0) - pad
    shape = tuple(ijk.max(axis=0) - lo + 1 + pad)
    local = ijk - lo
    shell = np.zeros(shape, dtype=bool)
    shell[tuple(local.T)] = True

    axis = int(np.argmax(np.abs(gravity)))
    up = -np.sign(gravity[axis])  # +1: the lattice axis points up (against gravity)
    layer = np.arange(shape[axis])
    height = up * layer  # grows upwards whichever way the axis points
    first_free = (up * local[:, axis]).min()
    wall_shape = [1, 1, 1]
    wall_shape[axis] = shape[axis]
    wall = np.broadcast_to((height < first_free).reshape(wall_shape), shape)

    closed = ndimage.binary_dilation(shell, structure=_SIX) | wall
    seed = np.zeros(shape, dtype=bool)
    seed[0, :, :] = seed[-1, :, :] = True
    seed[:, 0, :] = seed[:, -1, :] = True
    seed[:, :, 0] = seed[:, :, -1] = True
    seed &= ~closed
    exterior = ndimage.binary_propagation(seed, structure=_SIX, mask=~closed)
    exterior |= ndimage.binary_dilation(exterior, structure=_SIX) & ~shell & ~wall
    solid = ~exterior & ~wall
    return np.argwhere(solid) + lo
