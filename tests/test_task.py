"""The task shared by training, evaluation and the app: observation, reward, terminations."""

import math

import numpy as np
import pytest

from app import paths as P
from app.control.base import IdleController
from app.episode import Episode, sim_config_for
from app.sim.world import World
from app.task import (
    ACT_DIM,
    OBS_DIM,
    OBS_NAMES,
    PathTask,
    TaskConfig,
    observation,
    reward,
)


def _poses(ego, fol, pay):
    return np.array([[ego, fol, pay]], dtype=float)


def test_observation_shape_and_order():
    # Ego at (1, 0) heading 0.1, follower at (0.4, 0.1) heading -0.05, payload between.
    ego, fol, pay = (1.0, 0.0, 0.1), (0.4, 0.1, -0.05), (0.7, 0.05, 0.02)
    prev = np.array([[0.1, 0.2, 0.3, 0.4, 0.5]])
    obs = observation(_poses(ego, fol, pay), np.array([0.03]), np.array([-0.2]), prev)[0]
    assert obs.shape == (OBS_DIM,) == (len(OBS_NAMES),)
    assert obs[0] == pytest.approx(math.hypot(0.6, 0.1))  # robot distance
    assert obs[1] == pytest.approx(-0.2)  # heading error
    assert obs[2] == pytest.approx(0.03)  # cross-track error
    assert np.allclose(obs[3:8], prev[0])  # previous action
    assert obs[8] == pytest.approx(0.1 - 0.02)  # ego heading relative to payload
    assert obs[9] == pytest.approx(0.02 - (-0.05))  # payload heading relative to follower
    c, s = math.cos(0.1), math.sin(0.1)
    dx, dy = 0.7 - 1.0, 0.05
    assert obs[10:12] == pytest.approx([c * dx + s * dy, -s * dx + c * dy])  # payload in ego
    c2, s2 = math.cos(0.02), math.sin(0.02)
    dx, dy = 0.4 - 0.7, 0.1 - 0.05
    assert obs[12:14] == pytest.approx([c2 * dx + s2 * dy, -s2 * dx + c2 * dy])  # fol in pay
    assert obs[14] == pytest.approx(-0.05 - 0.1)  # ego-follower relative heading
    dx, dy = 0.4 - 1.0, 0.1
    assert obs[15:17] == pytest.approx([c * dx + s * dy, -s * dx + c * dy])  # fol in ego


def test_reward_matches_hand_computed_value():
    a = np.array([[0.4, 0.1, 0.4, 0.0, 0.1]])
    prev = np.array([[0.3, 0.0, 0.4, 0.0, 0.1]])
    r = reward(np.array([0.05]), np.array([0.2]), np.array([0.45]), a, prev, np.array([0.6]),
               np.array([False]), np.array([False]))
    expected = (4 * math.exp(-7 * 0.05) * math.exp(-3 * 0.2 / math.pi) * 0.45
                * math.exp(-0.05 * math.hypot(0.1, 0.1)))
    assert r[0] == pytest.approx(expected)
    # Penalties: outside the robot-distance band, dropped, off path; clipped at zero.
    r = reward(np.array([0.05]), np.array([0.2]), np.array([0.45]), a, prev, np.array([0.45]),
               np.array([False]), np.array([False]))
    assert r[0] == 0.0
    r = reward(np.array([0.0]), np.array([0.0]), np.array([5.0]), a, a, np.array([0.6]),
               np.array([False]), np.array([True]))  # 4 * 5 - 10 = 10
    assert r[0] == pytest.approx(10.0)


def _task_for(points):
    return PathTask(P.Path(points), 1, TaskConfig())


def test_terminations_fire_when_they_should():
    task = _task_for(P.straight(5.0, 0.005))
    good = _poses((0.275, 0, 0), (-0.275, 0, 0), (0.0, 0.0, 0.0))
    r = task.reset(good, np.array([0.55]))
    assert not r.done[0]
    r = task.evaluate(good, np.array([0.55]), np.array([1.0]))
    assert not r.done[0]
    # Robots too close, too far.
    for d in (0.45, 1.8):
        r = task.evaluate(_poses((d / 2, 0, 0), (-d / 2, 0, 0), (0, 0, 0)), np.array([0.55]),
                          np.array([1.0]))
        assert r.bad_distance[0] and r.done[0]
    # Payload fell.
    r = task.evaluate(good, np.array([0.1]), np.array([1.0]))
    assert r.dropped[0] and r.done[0]
    # Off the path by 0.5 m.
    off = _poses((0.275, 0.5, 0), (-0.275, 0.5, 0), (0.0, 0.5, 0.0))
    r = task.evaluate(off, np.array([0.55]), np.array([1.0]))
    assert r.off_path[0] and r.done[0]
    # Time limit.
    r = task.evaluate(good, np.array([0.55]), np.array([60.0]))
    assert r.timeout[0] and r.done[0]
    # Goal: within 0.3 m of the last waypoint, having come along the path.
    end = _poses((5.0, 0, 0), (4.45, 0, 0), (4.75, 0.0, 0.0))
    for x in np.linspace(0.5, 4.7, 20):
        task.evaluate(_poses((x + 0.275, 0, 0), (x - 0.275, 0, 0), (x, 0, 0)),
                      np.array([0.55]), np.array([1.0]))
    r = task.evaluate(end, np.array([0.55]), np.array([20.0]))
    assert r.success[0] and r.done[0]


def test_closed_path_does_not_complete_at_the_start():
    task = _task_for(P.figure_eight(radius=2.0))
    start = P.Path(P.figure_eight(radius=2.0)).start_pose()
    x, y, yaw = start
    r = task.reset(_poses((x + 0.275, y, yaw), (x - 0.275, y, yaw), (x, y, yaw)),
                   np.array([0.55]))
    assert not r.success[0]
    assert r.nearest[0] < 10


def test_signed_cross_track_error_in_the_observation():
    task = _task_for(P.straight(5.0, 0.005))
    for side in (1, -1):
        poses = _poses((1.275, 0.1 * side, 0), (0.725, 0.1 * side, 0), (1.0, 0.1 * side, 0))
        r = task.reset(poses, np.array([0.55]))
        assert r.paper_cte[0] == pytest.approx(0.1)
        assert r.obs[0, 2] == pytest.approx(0.1 * side)


def test_episode_uses_the_task_and_reports_both_metrics():
    path = P.Path(P.straight(5.0, 0.005))
    ep = Episode(World(sim_config_for(path)), path, IdleController())
    for _ in range(5):
        step = ep.step()
    assert step.command.shape == (ACT_DIM,)
    s = ep.summary()
    assert s["samples"] == 5 and not s["dropped"] and not s["completed"]
    assert {"cte_rmse", "he_rmse", "geo_cte_rmse", "geo_he_rmse"} <= set(s)
