"""The object's volume by carving the exterior (docs/method.md §2.3).

The surface voxels are placed in the grid of their bounding box, padded; the
exterior is flood-filled (6-connected) from the padding; what the fill does not reach,
surface plus interior, is the solid. A reconstructed shell is open on the face that stands
on the table and has small holes, and a plain fill would leak into it. So the fill runs
against a closed shell: the support plane (the layer just below the lowest surface
voxels along gravity: the object stands there) is a wall, and each surface voxel is grown
by one voxel along its own face, which closes small holes but not concavities. What the
fill touches of that growth is given back to the exterior, so it does not fatten the solid.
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

    closed = _close_across(shell, local, surface.normals) | wall
    seed = np.zeros(shape, dtype=bool)
    seed[0, :, :] = seed[-1, :, :] = True
    seed[:, 0, :] = seed[:, -1, :] = True
    seed[:, :, 0] = seed[:, :, -1] = True
    seed &= ~closed
    exterior = ndimage.binary_propagation(seed, structure=_SIX, mask=~closed)
    # The closing also spread faces one voxel past their edges and into their holes: what
    # the fill touches there, short of the shell itself, is exterior. Voxels behind a hole
    # are not touched (the hole voxel lies in between), so the interior stays closed.
    exterior |= ndimage.binary_dilation(exterior, structure=_SIX) & ~shell & ~wall
    return np.argwhere(~exterior & ~wall) + lo


def _close_across(shell: NDArray[np.bool_], local: NDArray[np.int64],
                  normals: NDArray[np.float64]) -> NDArray[np.bool_]:
    """The shell grown by one voxel *along* each voxel's surface (across its normal's axis).

    That closes one-voxel holes in a face without narrowing concavities: the walls of a
    notch grow along themselves, not into the notch.
    """
    closed = shell.copy()
    facing = np.argmax(np.abs(normals), axis=1)
    for axis in range(3):
        own = np.zeros_like(shell)
        own[tuple(local[facing == axis].T)] = True
        for other in {0, 1, 2} - {axis}:
            closed[tuple(slice(1, None) if a == other else slice(None) for a in range(3))] |= \
                own[tuple(slice(None, -1) if a == other else slice(None) for a in range(3))]
            closed[tuple(slice(None, -1) if a == other else slice(None) for a in range(3))] |= \
                own[tuple(slice(1, None) if a == other else slice(None) for a in range(3))]
    return closed

