"""The command lines of docs/interfaces.md, run as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from grasp.ply import read_ply


def run(*args, check_code=None):
    proc = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=120)
    if check_code is not None:
        assert proc.returncode == check_code, proc.stderr
    return proc


@pytest.fixture(scope="module")
def box_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("shapes") / "box.ply"
    run("grasp.shapes", "box", "--out", str(path), "--noise", "paper", "--seed", "3",
        check_code=0)
    return path


def test_shapes_writes_the_paper_point_counts(tmp_path):
    for name, count in (("sphere", 10000), ("cylinders", 21600)):
        out = tmp_path / f"{name}.ply"
        run("grasp.shapes", name, "--out", str(out), check_code=0)
        assert len(read_ply(out)) == count
    out = tmp_path / "open.ply"
    run("grasp.shapes", "box", "--no-bottom", "--points", "3000", "--out", str(out), check_code=0)
    cloud = read_ply(out)
    assert len(cloud) == 3000 and (cloud.normals[:, 2] < -0.9).sum() == 0


def test_plan_json_contract(box_ply):
    proc = run("grasp", "plan", str(box_ply), "--json", "--top", "3", "--table=0",
               "--gravity=0,0,-1", check_code=0)
    out = json.loads(proc.stdout)
    assert set(out) >= {"model", "grasps", "reason", "timing"}
    assert set(out["model"]) >= {"oriented_points", "voxels", "solid_voxels", "voxel_size"}
    assert out["model"]["oriented_points"] == 8400 and out["model"]["voxel_size"] == 0.007
    assert 1 <= len(out["grasps"]) <= 3 and out["reason"] is None
    g = out["grasps"][0]
    assert set(g) >= {"pose", "width", "contacts", "F1", "F2", "F3", "F"}
    assert len(g["pose"]) == 4 and all(len(r) == 4 for r in g["pose"]) and g["F3"] is None
    assert out["timing"]["total_s"] > 0
    scores = [x["F"] for x in out["grasps"]]
    assert scores == sorted(scores)


def test_plan_human_output_and_render(box_ply, tmp_path):
    png = tmp_path / "plan.png"
    proc = run("grasp", "plan", str(box_ply), "--table", "0", "--render", str(png), check_code=0)
    assert "surface voxels" in proc.stdout and "width mm" in proc.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_plan_no_feasible_grasp_is_exit_1_with_a_reason(tmp_path):
    import numpy as np

    from grasp.cloud import OrientedCloud
    from grasp.ply import write_ply

    d = np.random.default_rng(0).normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    path = tmp_path / "ball.ply"
    write_ply(path, OrientedCloud(d * 0.06, d))
    proc = run("grasp", "plan", str(path), "--json", check_code=1)
    out = json.loads(proc.stdout)
    assert out["grasps"] == [] and "too wide" in out["reason"]


@pytest.mark.parametrize(
    "content, args, message",
    [
        (b"not a ply at all", (), "not a PLY"),
        (b"ply\nformat ascii 1.0\nelement vertex 12\nproperty float x\nproperty float y\n"
         b"property float z\nend_header\n" + b"0 0 0\n" * 12, (), "no normals"),
        (None, ("--gravity", "0,0"), "--gravity"),
        (None, ("--gravity=0,0,0",), "--gravity must be a direction"),
        (None, ("--voxel-size", "-1"), "voxel_size"),
        (None, ("--top", "0"), "--top"),
        (None, ("--table", "nan"), "finite"),
        (None, ("--config", "/nonexistent.toml"), "cannot read"),
    ],
)
def test_plan_bad_input_is_exit_2_with_one_line(tmp_path, box_ply, content, args, message):
    path = box_ply
    if content is not None:
        path = tmp_path / "bad.ply"
        path.write_bytes(content)
    proc = run("grasp", "plan", str(path), *args, check_code=2)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_plan_config_file(box_ply, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[hand]\nfinger_lenght = 0.07\n")
    proc = run("grasp", "plan", str(box_ply), "--config", str(bad), check_code=2)
    assert "finger_lenght" in proc.stderr
    narrow = tmp_path / "narrow.toml"
    narrow.write_text("[hand]\nmax_opening = 0.02\n")  # the 30 mm box no longer fits
    proc = run("grasp", "plan", str(box_ply), "--config", str(narrow), "--json", check_code=1)
    assert json.loads(proc.stdout)["grasps"] == []


def test_bench_table1_and_profile_json():
    rows = json.loads(run("grasp.bench", "table1", "--json", "--repeats", "1",
                          check_code=0).stdout)["rows"]
    assert [r["model"] for r in rows] == ["box", "notched-box", "ellipsoid", "sphere",
                                          "cylinders"]
    for r in rows:
        assert set(r) >= {"model", "oriented_points", "voxels", "solid_voxels", "candidates",
                          "feasible", "time_s", "paper_time_s", "best"}
        assert r["feasible"] > 0 and r["time_s"] > 0
    assert rows[1]["paper_time_s"] is None and rows[0]["paper_time_s"] == 3.25
    profile = json.loads(run("grasp.bench", "profile", "--json", check_code=0).stdout)
    assert set(profile) == {"box", "notched-box"}
    for series in profile.values():
        assert set(series) == {"clean", "noisy"}
        for pts in series.values():
            assert all(len(p) == 2 and (p[1] is None or p[1] > 0) for p in pts)
