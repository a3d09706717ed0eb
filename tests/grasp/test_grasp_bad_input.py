"""Bad input never breaks the exit contract: exit 2 and one line naming the problem."""

from __future__ import annotations

import numpy as np
import pytest

from grasp.__main__ import main
from grasp.cloud import OrientedCloud
from grasp.planner import plan
from grasp.ply import write_ply
from grasp.shapes import make_shape


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    box = make_shape("box", noise="paper", seed=1)
    write_ply(d / "box.ply", box)
    write_ply(d / "scaled.ply", OrientedCloud(box.points * 1e12, box.normals))
    write_ply(d / "shifted.ply", OrientedCloud(box.points + 1e30, box.normals))
    raw = (d / "box.ply").read_bytes()
    (d / "short.ply").write_bytes(raw.replace(b"element vertex 8400", b"element vertex 8000"))
    header = "ply\nformat ascii 1.0\nelement vertex 10\n" + "".join(
        f"property float {p}\n" for p in ("x", "x", "y", "z", "nx", "ny", "nz"))
    (d / "dup.ply").write_text(header + "end_header\n" + "0 0 0 0 0 0 1\n" * 10)
    tomls = {"bool": "[hand]\nmax_opening = true\n", "step": "[planner]\nrotation_step = 1e-9\n",
             "section": "planner = 5\n", "string": '[planner]\ncollision_margin = "x"\n'}
    for name, text in tomls.items():
        (d / f"{name}.toml").write_text(text)
    return d


@pytest.mark.parametrize("args, words", [
    (["box.ply", "--voxel-size", "1e-6"], "grid cells"),
    (["box.ply", "--voxel-size", "1e-4"], "limit"),
    (["scaled.ply"], "coordinates reach"),
    (["shifted.ply"], "1e+30"),
    (["dup.ply"], "property 'x' twice"),
    (["short.ply"], "bytes after its 8000 vertices"),
    (["box.ply", "--config", "bool.toml"], "hand.max_opening must be a number, got bool"),
    (["box.ply", "--config", "step.toml"], "planner.rotation_step must be at least"),
    (["box.ply", "--config", "section.toml"], "[planner] must be a table"),
    (["box.ply", "--config", "string.toml"], "planner.collision_margin must be a number"),
    (["box.ply", "--gravity=0,0,1e-300"], "--gravity must be a direction"),
])
def test_bad_input_exits_2_with_one_line(files, capsys, monkeypatch, args, words):
    monkeypatch.chdir(files)
    with pytest.raises(SystemExit) as exit_:
        main(["plan", *args])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err


def test_far_outlier_clusters_are_dropped_with_a_note():
    box = make_shape("box", noise="paper", seed=1)
    stray = np.random.default_rng(0).normal(size=(500, 3)) * 0.05 + [10.0, 0.0, 0.0]
    cloud = OrientedCloud(np.vstack([box.points, stray]),
                          np.vstack([box.normals, np.tile([0.0, 0.0, 1.0], (500, 1))]))
    result = plan(cloud, table=0.0)
    assert result.grasps
    assert len(result.notes) == 1 and result.notes[0].startswith("dropped 500 of 8900 points")
    # the model spans the box only
    extent = np.ptp(result.model.solid_centres, axis=0)
    assert extent.max() < 0.2
