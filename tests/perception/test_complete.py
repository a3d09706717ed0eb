"""Completing the unseen side of an object below its top's outline
(perception.complete): constructed clouds with exact expectations."""

from __future__ import annotations

import numpy as np
import pytest

from perception.complete import complete_by_extrusion


def _box(size=(0.03, 0.12, 0.06), table=0.4, spacing=0.002, drop=()):
    """Oriented points on a box's top and four sides, standing on the table at the
    origin; `drop`: the outward normals (x, y) of the sides left out."""
    sx, sy, sz = (s / 2 for s in size)
    pts, nrm = [], []
    xs = np.arange(-sx, sx + 1e-9, spacing)
    ys = np.arange(-sy, sy + 1e-9, spacing)
    zs = np.arange(table + 0.004, table + 2 * sz + 1e-9, spacing)
    for x in xs:
        for y in ys:
            pts.append((x, y, table + 2 * sz))
            nrm.append((0, 0, 1))
    for (nx, ny) in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        if (nx, ny) in drop:
            continue
        along = ys if nx else xs
        for a in along:
            for z in zs:
                pts.append((nx * sx if nx else a, ny * sy if ny else a, z))
                nrm.append((nx, ny, 0))
    return np.array(pts, float), np.array(nrm, float)


def test_a_box_seen_from_one_side_gets_its_far_wall_back():
    p, n = _box(drop=((1, 0),))
    out = complete_by_extrusion(p, n, 0.4)
    assert out.added > 0
    wall, wn = out.points[-out.added:], out.normals[-out.added:]
    # the far wall: at x = +15 mm (within a grid cell), facing +x, from the foot to the top
    assert np.all(np.abs(wall[:, 0] - 0.015) < 0.004)
    assert np.median(wn[:, 0]) > 0.95 and np.all(np.abs(wn[:, 2]) < 1e-12)
    assert wall[:, 2].min() == pytest.approx(0.404) and wall[:, 2].max() <= 0.46 + 1e-9
    assert np.all(np.abs(wall[:, 1]) <= 0.06 + 0.004)


def test_a_box_seen_all_round_is_left_as_it_is():
    p, n = _box()
    out = complete_by_extrusion(p, n, 0.4)
    assert out.added == 0 and out.points is not None and len(out.points) == len(p)


def test_without_a_top_nothing_is_added():
    p, n = _box(drop=((1, 0),))
    side = n[:, 2] == 0
    out = complete_by_extrusion(p[side], n[side], 0.4)
    assert out.added == 0


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="same shape"):
        complete_by_extrusion(np.zeros((4, 3)), np.zeros((3, 3)), 0.0)
