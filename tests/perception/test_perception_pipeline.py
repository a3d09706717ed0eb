"""Render → reconstruct → compare with the ground truth; both pose modes; the CLI and its
failure cases. Fast settings (320×240, 24 views); the full ones live in perception.bench."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from grasp.ply import read_ply
from perception.__main__ import main as perception_main
from perception.cloud import Roi
from perception.evaluation import evaluate, smooth_mask, visible_mask
from perception.pipeline import PipelineOptions, build_model
from perception.sfm import ReconstructionError, SfmOptions
from sim_stubs.camera import capture_orbit, write_capture
from sim_stubs.scene import Scene, SceneConfig

pytestmark = pytest.mark.slow


def _score(capture, obj: str, cloud):
    with Scene(SceneConfig(obj, texture_size=64), capture.intrinsics) as scene:
        depths = [scene.render_depth(p) for p in capture.true_poses]
        surface = scene.object_surface(200000, include_bottom=False)
    return evaluate(cloud, surface, visible_mask(surface, capture.true_poses, depths,
                                                 capture.intrinsics),
                    smooth=smooth_mask(surface, sample=20000))


@pytest.mark.parametrize(("fixture", "obj", "roi", "table"), [
    ("box_orbit", "box", Roi((0.0, 0.0, 0.03), 0.11), None),
    ("container_orbit", "container", Roi((0.0, 0.0, 0.045), 0.09), None),
    ("big_box_orbit", "big_box", Roi((0.0, 0.0, 0.022), 0.11), (0.0, 0.0, 1.0, 0.0)),
])
def test_known_poses_reconstruct_the_true_surface(request, fixture, obj, roi, table):
    capture = request.getfixturevalue(fixture)
    result = build_model(capture.images, capture.names, capture.intrinsics, capture.poses, roi,
                         table=table)
    assert result.metric
    score = _score(capture, obj, result.cloud)
    assert score.median_error < 0.001
    assert score.p90_error < 0.003
    assert score.completeness > 0.85
    assert np.degrees(score.normal_error) < 8.0
    assert np.degrees(score.normal_p90) < 25.0
    # no slab of the table beside the straight bottom edges, with or without the known plane
    assert score.table_fraction < 0.005
    # the estimate errs low, never high (docs/perception.md): it is what refuses thin clouds
    assert result.coverage <= score.completeness + 0.03
    # refined poses are closer to the truth than the arm's (1 mm σ per axis)
    refined = np.linalg.norm(result.sparse.poses[:, :3, 3] - capture.true_poses[:, :3, 3], axis=1)
    given = np.linalg.norm(capture.poses[:, :3, 3] - capture.true_poses[:, :3, 3], axis=1)
    assert np.median(refined) < np.median(given)


def test_unknown_poses_map_and_are_placed_by_the_camera_centres(box_orbit):
    c = box_orbit
    options = PipelineOptions(sfm=SfmOptions(use_known_poses=False))
    result = build_model(c.images, c.names, c.intrinsics, c.poses, Roi((0.0, 0.0, 0.03), 0.11),
                         options)
    assert result.metric
    score = _score(c, "box", result.cloud)
    assert score.median_error < 0.0015 and score.completeness > 0.8


def test_no_poses_give_a_model_in_its_own_frame_that_is_the_box_up_to_similarity(box_orbit):
    c = box_orbit
    result = build_model(c.images, c.names, c.intrinsics)
    assert not result.metric
    import pycolmap

    reg = result.sparse.registered
    sim = pycolmap.estimate_sim3d(result.sparse.poses[reg, :3, 3], c.true_poses[reg, :3, 3])
    moved = result.cloud.points * sim.scale @ sim.rotation.matrix().T + sim.translation
    from grasp.cloud import OrientedCloud

    score = _score(c, "box", OrientedCloud(moved, result.cloud.normals @ sim.rotation.matrix().T))
    assert score.median_error < 0.0015


def _run_cli(tmp_path: Path, capture, *extra: str) -> tuple[int, str]:
    folder = tmp_path / "images"
    write_capture(folder, capture)
    out = tmp_path / "cloud.ply"
    args = ["model", str(folder), "--camera", str(folder / "CAMERA.json"), "--out", str(out),
            *extra]
    return perception_main(args), str(out)


def test_cli_writes_the_world_frame_cloud_with_negative_roi_and_debug_output(tmp_path, box_orbit):
    folder = tmp_path / "images"
    write_capture(folder, box_orbit)
    out, debug = tmp_path / "cloud.ply", tmp_path / "debug"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run([sys.executable, "-m", "perception", "model", str(folder), "--camera",
                           str(folder / "CAMERA.json"), "--poses", str(folder / "POSES.json"),
                           "--roi=-0.002,0.001,0.03,0.11", "--table=0", "--out", str(out),
                           "--debug-dir",
                           str(debug)], capture_output=True, text=True, env=env, timeout=240)
    assert done.returncode == 0, done.stderr
    cloud = read_ply(out)
    assert len(cloud) > 1000
    near_box = (np.abs(cloud.points[:, 0]) < 0.02) & (np.abs(cloud.points[:, 1]) < 0.065)
    assert near_box.mean() > 0.99 and cloud.points[:, 2].min() > 0
    assert (debug / "cloud.png").stat().st_size > 1000
    assert (debug / "sparse" / "points3D.bin").exists()
    # quiet: only our own progress and result lines, nothing of COLMAP's log
    lines = done.stderr.strip().splitlines()
    assert lines and all(line.startswith("[") for line in lines[:-1]), done.stderr
    assert "oriented points" in lines[-1] and "cover" in lines[-1]


def test_too_few_images_exit_1_without_a_cloud(tmp_path, box_orbit, capsys):
    from sim_stubs.camera import OrbitCapture

    few = OrbitCapture(box_orbit.images[:2], box_orbit.names[:2], box_orbit.intrinsics,
                       box_orbit.true_poses[:2], box_orbit.poses[:2])
    code, out = _run_cli(tmp_path, few, "--poses", str(tmp_path / "images" / "POSES.json"))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and not Path(out).exists()
    assert "too few images" in err[-1]


def test_images_that_do_not_overlap_exit_1(tmp_path):
    from sim_stubs.camera import OrbitCapture

    shots = [capture_orbit("box", 8, 1, 0.25, FAST_CAMERA_LOCAL(), seed=s, texture_size=256)
             for s in range(4)]
    mixed = OrbitCapture([s.images[2 * i] for i, s in enumerate(shots)],
                         [f"v{i}.png" for i in range(4)], shots[0].intrinsics,
                         np.array([s.true_poses[2 * i] for i, s in enumerate(shots)]),
                         np.array([s.true_poses[2 * i] for i, s in enumerate(shots)]))
    with pytest.raises(ReconstructionError) as caught:
        build_model(mixed.images, mixed.names, mixed.intrinsics, mixed.poses)
    assert caught.value.reason == "no-overlap"


def FAST_CAMERA_LOCAL():  # noqa: N802 - the conftest constant, without importing conftest
    from perception.geometry import CameraIntrinsics

    return CameraIntrinsics.default(320, 240, np.radians(50.0))  # failures need no detail


def test_plain_object_on_a_textured_table_is_refused_for_too_little_texture():
    plain = capture_orbit("box", 12, 1, 0.25, FAST_CAMERA_LOCAL(), texture="none", seed=3,
                          texture_size=512)
    with pytest.raises(ReconstructionError) as caught:
        build_model(plain.images, plain.names, plain.intrinsics, plain.poses,
                    Roi((0.0, 0.0, 0.03), 0.1), table=(0.0, 0.0, 1.0, 0.0))
    assert caught.value.reason == "textureless"
    assert str(caught.value).startswith("too little texture on the object")


def test_textureless_object_exit_1_and_says_so(tmp_path, capsys):
    plain = capture_orbit("box", 12, 1, 0.25, FAST_CAMERA_LOCAL(), textured=False)
    code, out = _run_cli(tmp_path, plain, "--poses", str(tmp_path / "images" / "POSES.json"))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and not Path(out).exists()
    assert err[-1].startswith("error: too little texture")


def test_reconstruction_that_misses_the_object_exit_1(tmp_path, box_orbit, capsys):
    code, out = _run_cli(tmp_path, box_orbit, "--poses", str(tmp_path / "images" / "POSES.json"),
                         "--roi=0.25,0.25,0.03,0.05")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and not Path(out).exists()
    assert err[-1].startswith("error: object not covered")


@pytest.mark.parametrize("problem", ["roi", "camera", "poses", "missing-dir"])
def test_bad_arguments_and_unreadable_inputs_exit_2_with_one_line(tmp_path, box_orbit, capsys,
                                                                 problem):
    folder = tmp_path / "images"
    write_capture(folder, box_orbit)
    camera, poses = folder / "CAMERA.json", folder / "POSES.json"
    if problem == "camera":
        camera.write_text('{"width": 320, "height": 240, "fx": 300}')
    if problem == "poses":
        data = json.loads(poses.read_text())
        data[box_orbit.names[0]] = [[1, 0, 0], [0, 1, 0]]
        poses.write_text(json.dumps(data))
    roi = "--roi=1,2,3" if problem == "roi" else "--roi=0,0,0.03,0.1"
    image_dir = tmp_path / "nowhere" if problem == "missing-dir" else folder
    code = perception_main(["model", str(image_dir), "--camera", str(camera), "--poses",
                            str(poses), roi, "--out", str(tmp_path / "c.ply")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: ")
    assert not (tmp_path / "c.ply").exists()
    with pytest.raises(SystemExit) as exited:
        perception_main(["model", str(folder)])  # --camera and --out missing
    assert exited.value.code == 2
