"""``python -m sim_stubs.camera``: the arm-pose noise is given in SI units (m, rad)."""

from __future__ import annotations

import json

import numpy as np

from sim_stubs.camera import main as camera_main


def test_pose_noise_angle_is_in_radians(tmp_path):
    out = tmp_path / "orbit"
    code = camera_main([str(out), "--views", "6", "--rings", "1", "--size", "64x48",
                        "--pose-noise", "0.001,0.02", "--seed", "3"])
    assert code == 0
    given = json.loads((out / "POSES.json").read_text())
    true = json.loads((out / "TRUE_POSES.json").read_text())
    angles = []
    for name, pose in given.items():
        r = np.asarray(pose)[:3, :3] @ np.asarray(true[name])[:3, :3].T
        angles.append(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
    # |N(0, 0.02 rad)| turns: ~0.013 rad typical; 0.02° would be ~0.0002 rad
    assert 0.002 < np.median(angles) < 0.06
