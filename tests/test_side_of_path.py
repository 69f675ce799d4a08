"""Which side of the path the pair is on: the paper's 17 inputs cannot tell, the preview
layout can (the policy card's ``known_limits``).

With the formation aligned with a straight path at a lateral offset d, the paper node's
inputs are the same for +d and -d (its cross-track error is unsigned, and every other input
is the formation's own relative pose or the previous action). A memoryless policy then
commands the same for both, so it cannot steer back from both sides; a mirror-symmetric
one commands no turn at all there, so any such offset is an equilibrium it keeps.
"""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app import paths as P
from app.control.base import ControlInput
from app.control.policy import PolicyController
from app.episode import Episode, sim_config_for
from app.layouts import LAYOUTS
from app.sim.world import World
from app.task import PathTask, TaskConfig

ROOT = Path(__file__).resolve().parents[1]
DRIVING = np.array([[0.3, 0.0, 0.3, 0.0, 0.0]])  # both forward, no turn: mirror-invariant


def _inputs_at_offset(offset: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper inputs (17) and the extra ones (9: signed error, path ahead) of an aligned
    formation ``offset`` metres left of a straight path, after a step of straight driving."""
    task = PathTask(P.TrackedPath(P.straight(6.0, 0.005)), 1, TaskConfig())
    poses = np.array([[[1.275, offset, 0.0], [0.725, offset, 0.0], [1.0, offset, 0.0]]])
    task.reset(poses, np.array([0.55]))
    r = task.evaluate(poses, np.array([0.55]), np.array([0.02]), DRIVING)
    return r.obs[0], r.extra[0]


def test_the_papers_inputs_are_the_same_on_both_sides_of_the_path():
    for d in (0.02, 0.1, 0.3):
        left, left_extra = _inputs_at_offset(d)
        right, right_extra = _inputs_at_offset(-d)
        left_preview = LAYOUTS["preview"].assemble(left, left_extra)
        right_preview = LAYOUTS["preview"].assemble(right, right_extra)
        np.testing.assert_array_equal(left, right)
        assert left[2] == pytest.approx(d)  # unsigned e_c
        # The preview layout's signed error (input 17) and path ahead do tell them apart.
        assert left_preview[17] == pytest.approx(d) and right_preview[17] == pytest.approx(-d)
        assert not np.allclose(left_preview, right_preview)


def _shipped(folder: Path) -> tuple[PolicyController, dict]:
    card = json.loads((folder / "policy.json").read_text())
    return PolicyController.load(folder / "policy.pt"), card


def _steers_back(ctrl: PolicyController, offset: float, settle: int = 150, hold: int = 50
                 ) -> None:
    """Started ``offset`` metres off a straight path (S1, mid height), never ending the
    episode, and within 15 mm of it from step ``settle`` for ``hold`` steps."""
    path = P.TrackedPath(P.straight(8.0, 0.005), "straight")
    config = replace(sim_config_for(path, "S1", "mid", 0), start=(0.6, offset, 0.0))
    episode = Episode(World(config), path, ctrl, TaskConfig.for_evaluation(path))
    for k in range(settle + hold):
        step = episode.step()
        assert not step.done
        if k >= settle:
            assert abs(step.result.geo_cte[0]) < 0.015, (offset, k)


def test_the_shipped_paper_policy_steers_back_only_with_its_side_memory():
    """A speed_side policy (app/side.py) carries the side in the node's unused v_fx - v_fy
    and steers back from either side of the path (one side guessed wrong at first). One
    without it gets the same 17 inputs on both sides, and a mirror-symmetric actor then
    commands no turn at all: the offset stays (the card's known_limits)."""
    ctrl, card = _shipped(ROOT / "policies")
    assert card["layout"]["name"] == "paper"
    if card["config"]["env"].get("follower_action") == "speed_side":
        # The wrong first guess costs about 3 s (known_limits). From 3 cm the wrong guess is
        # 6 cm off, just under FLIP: a side estimate whose motion model is exact keeps it,
        # and the pair settles 5 cm off the path for good (the blend and midpoint policies
        # with --side-start guess, policies/TRAINING_LOG.md); the shipped one comes back.
        for offset in (0.1, -0.1, 0.03, -0.03):
            _steers_back(ctrl, offset, settle=250)
        return
    obs, _ = _inputs_at_offset(0.1)
    cmd = ctrl.act(ControlInput(0.0, np.zeros((3, 3)), obs, None))
    if card["layout"].get("mirror_symmetric"):
        assert cmd[[1, 4]] == pytest.approx([0.0, 0.0], abs=1e-6)
        assert cmd[2] == pytest.approx(cmd[3], abs=1e-6)  # the node's v_fx = v_fy
    assert cmd[0] > 0.1  # it does drive on


def test_the_preview_policy_steers_back_to_the_path_from_either_side():
    ctrl, card = _shipped(ROOT / "policies" / "preview")
    assert card["layout"]["name"] == "preview"
    for offset in (0.1, -0.1):
        obs, extra = _inputs_at_offset(offset)
        turn = ctrl.act(ControlInput(0.0, np.zeros((3, 3)), obs, None, extra))[1]
        assert np.sign(turn) == -np.sign(offset) and abs(turn) > 0.05  # towards the path
        _steers_back(ctrl, offset, settle=149, hold=1)  # within 15 mm at 3 s
