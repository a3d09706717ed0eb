"""The oriented-cloud value type and its PLY files: bad input is a named error, never a
traceback, a hang or a silent result."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from grasp.cloud import MIN_POINTS, CloudError, OrientedCloud
from grasp.ply import read_ply, write_ply


def _cloud(n=50, seed=0):
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    return rng.normal(size=(n, 3)) * 0.05, normals


def test_normals_are_normalised_and_arrays_frozen():
    p, n = _cloud()
    cloud = OrientedCloud(p, n * 7.0)
    assert np.allclose(np.linalg.norm(cloud.normals, axis=1), 1.0)
    with pytest.raises(ValueError):
        cloud.points[0, 0] = 1.0
    p[0, 0] = 123.0
    assert cloud.points[0, 0] != 123.0  # a copy, not a view of the caller's array


@pytest.mark.parametrize(
    "points, normals, message",
    [
        (np.zeros((20, 2)), np.ones((20, 3)), "N×3"),
        (np.zeros((20, 3)), np.ones((19, 3)), "differ in count"),
        (np.zeros((3, 3)), np.ones((3, 3)), "too few points"),
        (np.zeros((0, 3)), np.ones((0, 3)), "too few points"),
        (np.full((20, 3), np.nan), np.ones((20, 3)), "points contain NaN"),
        (np.zeros((20, 3)), np.full((20, 3), np.inf), "normals contain NaN or infinite"),
        (np.zeros((20, 3)), np.zeros((20, 3)), "zero length"),
        ([["a", "b", "c"]] * 20, np.ones((20, 3)), "not numeric"),
    ],
)
def test_invalid_clouds_name_the_problem(points, normals, message):
    with pytest.raises(CloudError, match=message):
        OrientedCloud(points, normals)


finite = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(MIN_POINTS, 60),
    bad=st.sampled_from([np.nan, np.inf, -np.inf]),
    where=st.sampled_from(["points", "normals"]),
    index=st.integers(0, 10_000),
    data=st.data(),
)
def test_any_non_finite_value_is_rejected(n, bad, where, index, data):
    points = data.draw(hnp.arrays(np.float64, (n, 3), elements=finite))
    normals = data.draw(hnp.arrays(np.float64, (n, 3), elements=st.floats(0.1, 1.0)))
    target = points if where == "points" else normals
    target.flat[index % target.size] = bad
    with pytest.raises(CloudError, match=f"{where} contain NaN or infinite"):
        OrientedCloud(points, normals)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(MIN_POINTS, 40), k=st.integers(0, 39))
def test_any_zero_normal_is_rejected(n, k):
    points, normals = _cloud(n)
    normals[k % n] = 0.0
    with pytest.raises(CloudError, match="zero length"):
        OrientedCloud(points, normals)


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_round_trip_in_every_format(tmp_path, fmt):
    points, normals = _cloud(30)
    cloud = OrientedCloud(points, normals)
    path = tmp_path / "c.ply"
    if fmt == "binary_little_endian":
        write_ply(path, cloud)
    else:
        header = (f"ply\nformat {fmt} 1.0\nelement vertex 30\n"
                  + "".join(f"property float {p}\n" for p in ("x", "y", "z", "nx", "ny", "nz"))
                  + "element face 0\nproperty list uchar int vertex_indices\nend_header\n")
        rows = np.hstack([cloud.points, cloud.normals]).astype(np.float32)
        if fmt == "ascii":
            body = "".join(" ".join(f"{v:.9g}" for v in r) + "\n" for r in rows).encode()
        else:
            body = b"".join(struct.pack(">6f", *r) for r in rows)
        path.write_bytes(header.encode() + body)
    back = read_ply(path)
    tol = 0 if fmt == "binary_little_endian" else 1e-6
    assert np.allclose(back.points, cloud.points, atol=tol)
    assert np.allclose(back.normals, cloud.normals, atol=1e-6)


def test_ply_errors_name_the_problem(tmp_path):
    cases = {
        "text.ply": (b"hello world\n", "not a PLY file"),
        "nonormals.ply": (b"ply\nformat ascii 1.0\nelement vertex 12\nproperty float x\n"
                          b"property float y\nproperty float z\nend_header\n" + b"0 0 0\n" * 12,
                          "no normals"),
        "short.ply": (b"ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
                      + b"".join(b"property double %s\n" % p for p in
                                 (b"x", b"y", b"z", b"nx", b"ny", b"nz"))
                      + b"end_header\n" + b"\0" * 100, "truncated"),
        "noheader.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\n", "no end_header"),
        "nan.ply": (b"ply\nformat ascii 1.0\nelement vertex 12\n"
                    + b"".join(b"property float %s\n" % p for p in
                               (b"x", b"y", b"z", b"nx", b"ny", b"nz"))
                    + b"end_header\n" + b"nan 0 0 0 0 1\n" * 12, "NaN"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(CloudError, match=message):
            read_ply(path)
    with pytest.raises(CloudError, match="cannot read"):
        read_ply(tmp_path / "missing.ply")


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_after_a_ply_magic_never_crash_the_reader(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("fuzz") / "f.ply"
    path.write_bytes(b"ply\n" + blob)
    try:
        cloud = read_ply(path)
    except CloudError as exc:
        assert str(exc)
    else:
        assert len(cloud) >= MIN_POINTS
