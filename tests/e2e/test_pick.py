"""The full pick, end to end, of two different objects (docs/sim.md "The full pick"):
`python -m app demo --sim`'s own run — the simulated robot started as `app run --sim`, the
pick with a place target over Zenoh, orbit, model, plan with F3, drive, re-correct,
grasp, lift, carry, place — and the world's true object pose at the end."""

from __future__ import annotations

import json

import pytest

from app.demo import main, run_pick


@pytest.mark.parametrize("obj", ["box", "cylinder"])
def test_pick_and_place_within_2_cm(obj: str, tmp_path) -> None:
    rep = run_pick(obj, 0, time_scale=8.0, out=tmp_path, timeout=200.0, robot=f"pick{obj}")
    assert rep.state == "succeeded", (rep.error, rep.message, rep.last_crash)
    assert rep.placement_error is not None and rep.placement_error <= 0.02
    assert rep.placed
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["placed"] and {"orbit", "model", "plan", "grasp", "place"} <= set(
        report["stages"])
    assert (tmp_path / "grasp.png").stat().st_size > 0
    assert (tmp_path / "model.png").stat().st_size > 0


def test_demo_refuses_bad_arguments_in_one_line(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--sim", "--object", "no-such-thing"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--object" in err[0]
