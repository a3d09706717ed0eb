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


def _can_front(radius=0.019, height=0.14, table=0.4, arc=np.radians(140), noise=0.0005,
               centre=(0.87, -0.11), seed=0):
    """Oriented points on the front arc (facing −x) of a vertical cylinder, no top: what
    the wrist camera sees of a tall can from beside the table."""
    rng = np.random.default_rng(seed)
    t = np.pi + np.linspace(-arc / 2, arc / 2, 60)
    z = np.arange(table + 0.004, table + height, 0.002)
    tt, zz = np.meshgrid(t, z, indexing="ij")
    radial = np.column_stack([np.cos(tt.ravel()), np.sin(tt.ravel())])
    r = radius + rng.normal(0, noise, len(radial))
    pts = np.column_stack([np.asarray(centre) + r[:, None] * radial, zz.ravel()])
    return pts, np.column_stack([radial, np.zeros(len(radial))])


def test_a_tall_can_seen_from_one_side_gets_its_far_arc_back():
    from perception.complete import complete_by_revolution

    p, n = _can_front()
    assert complete_by_extrusion(p, n, 0.4).added == 0  # no top to extrude
    out = complete_by_revolution(p, n, 0.4)
    assert out.added > 0
    wall, wn = out.points[-out.added:], out.normals[-out.added:]
    offset = wall[:, :2] - (0.87, -0.11)
    assert np.allclose(np.linalg.norm(offset, axis=1), 0.019, atol=0.001)
    assert (offset[:, 0] > -0.019 * np.cos(np.radians(70)) - 1e-3).all()  # the unseen side
    assert offset[:, 0].max() > 0.018  # round to the far side
    assert np.allclose(wn[:, :2], offset / np.linalg.norm(offset, axis=1, keepdims=True),
                       atol=0.05)
    assert wall[:, 2].min() >= 0.404 - 1e-9 and wall[:, 2].max() <= 0.54 + 1e-9


@pytest.mark.parametrize("case", ["flat face", "narrow arc", "too wide"])
def test_what_is_not_a_can_gets_nothing(case):
    from perception.complete import complete_by_revolution

    if case == "flat face":
        p, n = _box(drop=((1, 0), (0, 1), (0, -1)))
        p, n = p[n[:, 2] < 0.5], n[n[:, 2] < 0.5]  # its −x face alone, no top
    elif case == "narrow arc":
        p, n = _can_front(arc=np.radians(60))
    else:
        p, n = _can_front(radius=0.08)
    assert complete_by_revolution(p, n, 0.4).added == 0
