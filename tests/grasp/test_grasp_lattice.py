"""The lattice neighbourhood index and the pair table it serves (grasp.lattice, grasp.contact).

The index must find every voxel near a line (it may add some farther ones, never drop one),
and the pair table built through it must equal the one that pairs every P1 with every voxel.
"""

from __future__ import annotations

import numpy as np
import pytest

from grasp import contact
from grasp.candidates import Support
from grasp.cloud import OrientedCloud
from grasp.config import PlannerConfig
from grasp.frames import reference_axes
from grasp.lattice import LatticeIndex, morton
from grasp.model import build_model
from grasp.shapes import make_shape

GRAVITY = np.array([0.0, 0.0, -1.0])


def test_morton_interleaves_the_bits():
    ijk = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [3, 5, 6], [(1 << 21) - 1, 0, 0]])
    # bit b of i goes to 3b + 2, of j to 3b + 1, of k to 3b
    assert morton(ijk).tolist() == [4, 2, 1, 0b011101110, sum(4 << (3 * b) for b in range(21))]


def test_near_lines_finds_every_voxel_within_the_radius():
    rng = np.random.default_rng(4)
    voxel = 0.007
    ijk = np.unique(rng.integers(0, 40, size=(3000, 3)), axis=0)
    centres = (ijk + 0.5) * voxel + np.array([-0.1, 0.2, 0.05])
    index = LatticeIndex.build(centres, voxel)
    assert len(index.levels) > 2
    lines = rng.integers(0, len(centres), 60)
    axis = rng.normal(size=(60, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    radius = rng.uniform(0.005, 0.06, 60)
    for level in (0, 1, 2):
        line, node = index.near_lines(centres[lines], axis, radius, level)
        here = index.levels[level]
        owner = np.repeat(line, here.count[node])
        found = set(zip(owner.tolist(), index.voxels(node, level).tolist(), strict=True))
        q = centres[None, :, :] - centres[lines][:, None, :]
        along = np.einsum("lvk,lk->lv", q, axis)
        near = np.einsum("lvk,lvk->lv", q, q) - along**2 <= radius[:, None] ** 2
        wanted = set(zip(*(a.tolist() for a in np.nonzero(near)), strict=True))
        assert wanted <= found
        assert len(found) < len(lines) * len(centres)  # it does prune


@pytest.mark.parametrize("name", ["box", "cylinders"])
def test_pair_table_through_the_index_equals_the_dense_one(monkeypatch, name):
    config = PlannerConfig()
    cloud = make_shape(name, noise="paper", seed=2)
    if name == "box":  # long enough for the index to leave voxels out
        cloud = OrientedCloud(cloud.points * np.array([1.0, 3.0, 1.0]), cloud.normals)
    model = build_model(cloud, config, GRAVITY)
    centres, x = model.surface_centres, -model.surface_normals
    z0, y0 = reference_axes(x, GRAVITY)
    p1 = np.arange(len(centres))
    shift = Support.of(centres, 0.0, config.voxel_size).shift_bound(p1, x, config)
    tables = []
    for small in (10**9, 0):
        monkeypatch.setattr(contact, "SMALL_MODEL", small)
        tables.append(contact.pair_table(centres, p1, x, z0, y0, config, shift=shift,
                                         chunk=16))
    (code_a, a), (code_b, b) = tables
    np.testing.assert_array_equal(code_a, code_b)
    for field in ("group_start", "group", "voxel", "a", "b", "d"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert (code_a == 0).sum() > 0 and len(a.group) > 0
