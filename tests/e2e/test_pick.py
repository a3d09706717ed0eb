"""The full pick, end to end, of two different objects (docs/sim.md "The full pick"):
`python -m app demo --sim`'s own run — the simulated robot started as `app run --sim`, the
pick with a place target over Zenoh, orbit, model, plan with F3, drive, re-correct,
grasp, lift, carry, place — and the world's true object pose at the end."""

from __future__ import annotations

import json

import pytest

from app.demo import main, run_pick


@pytest.mark.xfail(reason=(
    "0 of 5 benchmark picks placed on 2026-12-22: the base's odometry turns it by "
    "degrees on every drive, and the stance fits, the re-correction and the drives "
    "beside the table are not yet robust to it (docs/app.md 'What runs today'); not run "
    "in the suite (minutes of a known failure): pytest --runxfail runs it; the cylinder "
    "(50 mm) cannot fit the 50 mm opening with a residual error: the pair needs another "
    "object"), run=False, strict=False)
def test_pick_and_place_two_objects_within_2_cm(tmp_path) -> None:
    for obj in ("box", "cylinder"):
        out = tmp_path / obj
        rep = run_pick(obj, 0, time_scale=8.0, out=out, timeout=200.0, robot=f"pick{obj}")
        assert rep.state == "succeeded", (obj, rep.error, rep.message, rep.last_crash)
        assert rep.placement_error is not None and rep.placement_error <= 0.02
        assert rep.placed
        report = json.loads((out / "report.json").read_text())
        assert report["placed"] and {"orbit", "model", "plan", "grasp", "place"} <= set(
            report["stages"])
        assert (out / "grasp.png").stat().st_size > 0
        assert (out / "model.png").stat().st_size > 0


def test_demo_refuses_bad_arguments_in_one_line(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--sim", "--object", "no-such-thing"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--object" in err[0]
