"""Starts off the path (app/rl/starts.py, ``validate --starts``): real physics, a straight
dense path, the pair started aligned with it to one side."""

import json

import numpy as np
import pytest

from app.control.base import Controller, command_from_body_twists
from app.rl.starts import BACK_BY, BACK_CTE, start_episode, straight_path, validate_starts
from app.rl.validate import main


class _StraightAhead(Controller):
    """Drives straight on and never steers: it keeps whatever offset it starts with."""

    name = "straight_ahead"

    def act(self, inp) -> np.ndarray:
        return command_from_body_twists(inp.poses, (0.3, 0.0), (0.3, 0.0))


def test_a_controller_that_does_not_steer_back_is_reported_off_the_path():
    r = start_episode(_StraightAhead(), straight_path(), -0.05, "S1", "mid")
    assert r["back_s"] is None and not r["ended"]
    assert r["final_cte"] == pytest.approx(0.05, abs=0.01) and r["final_cte"] > BACK_CTE


def test_the_baseline_comes_back_from_both_sides_and_the_cli_writes_the_summary(tmp_path,
                                                                                capsys):
    s = validate_starts("baseline", workers=2, offsets=(-0.05, 0.05))
    assert s["set"] == "starts" and s["episodes"] == 8  # S1 and S2, both heights
    assert s["back"] == 8 and s["not_back"] == [] and s["ended"] == 0
    assert 0.0 < s["back_s_max"] <= BACK_BY and s["final_cte_max"] < BACK_CTE
    assert {r["offset"] for r in s["results"]} == {-0.05, 0.05}
    assert all(r["cte_max"] >= 0.05 - 0.005 for r in s["results"])  # it did start off
    with pytest.raises(SystemExit):
        main(["baseline", "--starts", "--bumps"])
    assert "different sets" in capsys.readouterr().err
    out = tmp_path / "starts.jsonl"
    assert main(["baseline", "--starts", "--out", str(out)]) == 0  # every offset, 32 starts
    (line,) = out.read_text().splitlines()
    full = json.loads(line)
    assert full["set"] == "starts" and full["episodes"] == 32 and full["back"] == 32
    assert json.loads(capsys.readouterr().out)["back"] == 32
