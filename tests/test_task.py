"""The task shared by training, evaluation and the app: observation, reward, terminations."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app import paths as P
from app.control.base import IdleController
from app.episode import Episode, sim_config_for
from app.sim.world import World
from app.task import (
    ACT_DIM,
    FAILURE_PENALTY,
    FORMATION_DISTANCE,
    OBS_DIM,
    OBS_NAMES,
    PathTask,
    TaskConfig,
    observation,
    perturb_action,
    reward_terms,
    sanitize_action,
)

ROOT = Path(__file__).resolve().parents[1]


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
    assert obs[14] == pytest.approx(0.1 - (-0.05))  # yaw_e - yaw_f, as the paper's node
    dx, dy = 0.4 - 1.0, 0.1
    assert obs[15:17] == pytest.approx([c * dx + s * dy, -s * dx + c * dy])  # fol in ego


def _terms(kind, e_c, e_h, v, a, prev, d_r, dropped=False, off=False, **weights):
    return reward_terms(kind, e_c=np.array([e_c]), e_h=np.array([e_h]),
                        geo_cte=np.array([e_c]), geo_he=np.array([e_h]),
                        v_forward=np.array([v]), v_along=np.array([v]), action=a,
                        prev_action=prev, d_r=np.array([d_r]), dropped=np.array([dropped]),
                        off_path=np.array([off]), **weights)


def test_paper_reward_matches_hand_computed_value():
    a = np.array([[0.4, 0.1, 0.4, 0.0, 0.1]])
    prev = np.array([[0.3, 0.0, 0.4, 0.0, 0.1]])
    t = _terms("paper", 0.05, 0.2, 0.45, a, prev, 0.6)
    expected = (4 * math.exp(-7 * 0.05) * math.exp(-3 * 0.2 / math.pi) * 0.45
                * math.exp(-0.05 * math.hypot(0.1, 0.1)))
    assert t["total"][0] == pytest.approx(expected)
    # Penalties: outside the robot-distance band, dropped, off path; clipped at zero.
    t = _terms("paper", 0.05, 0.2, 0.45, a, prev, 0.45)
    assert t["total"][0] == 0.0 and t["before_clip"][0] < 0 and t["penalty_bad_distance"][0]
    t = _terms("paper", 0.0, 0.0, 5.0, a, a, 0.6, off=True)  # 4 * 5 - 10 = 10
    assert t["total"][0] == pytest.approx(10.0)


def test_precise_reward_is_steep_at_the_centimetre_scale_and_keeps_penalties():
    a = np.zeros((1, 5))
    def total(kind, e_c):
        return _terms(kind, e_c, 0.0, 0.4, a, a, 0.6)["total"][0]
    # The paper's exp(-7 e_c) barely cares about 2 cm; ours loses about a third of it.
    assert total("paper", 0.02) / total("paper", 0.0) > 0.85
    assert total("precise", 0.02) / total("precise", 0.0) < 0.72
    assert total("precise", 0.01) > total("precise", 0.02) > total("precise", 0.05)
    # Failures cost, unclipped, FAILURE_PENALTY unless told otherwise.
    failed = _terms("precise", 0.0, 0.0, 0.4, a, a, 0.6, dropped=True)
    assert failed["total"][0] == pytest.approx(failed["positive"][0] - FAILURE_PENALTY)
    costly = _terms("precise", 0.0, 0.0, 0.4, a, a, 0.49, failure_penalty=40.0)
    assert costly["total"][0] == pytest.approx(costly["positive"][0] - 40.0)
    ok = _terms("precise", 0.0, 0.0, 0.4, a, a, 0.6, failure_penalty=40.0)
    assert ok["total"][0] == pytest.approx(ok["positive"][0]) and ok["total"][0] > 0
    for bad in (-1.0, 101.0, float("nan")):
        with pytest.raises(ValueError, match="failure_penalty"):
            TaskConfig(reward="precise", failure_penalty=bad)
    with pytest.raises(ValueError, match="failure_penalty"):
        TaskConfig(reward="paper", failure_penalty=20.0)


def test_distance_weight_holds_the_formation_in_the_precise_reward_only():
    a = np.zeros((1, 5))
    def total(d_r, w):
        return _terms("precise", 0.01, 0.02, 0.4, a, a, d_r, distance_weight=w)["total"][0]
    # At the start distance the term costs nothing; closing towards the 0.5 m failure costs
    # more the closer it gets (2 cm off: about half the weight), and w = 0 ignores it.
    assert total(FORMATION_DISTANCE, 0.25) == pytest.approx(total(FORMATION_DISTANCE, 0.0))
    assert total(0.53, 0.0) == pytest.approx(total(FORMATION_DISTANCE, 0.0))
    lost = 1 - total(0.53, 0.25) / total(FORMATION_DISTANCE, 0.25)
    assert lost == pytest.approx(0.25 * (1 - math.exp(-0.02 / 0.03)))
    assert total(0.58, 0.25) < total(0.56, 0.25) < total(FORMATION_DISTANCE, 0.25)
    with pytest.raises(ValueError, match="distance_weight"):
        TaskConfig(reward="paper", distance_weight=0.2)
    with pytest.raises(ValueError, match="distance_weight"):
        TaskConfig(reward="precise", distance_weight=1.5)
    # The training env passes it to the task.
    from app.rl.env import EnvConfig, WorldBatch
    env = EnvConfig(num_envs=2, num_workers=1, distance_weight=0.3,
                    paths=[("s", P.straight(5.0, 0.005))])
    assert WorldBatch(env, np.arange(2)).task.config.distance_weight == 0.3


def test_closing_scale_steepens_the_formation_term_below_the_start_distance_only():
    """--closing-scale: the formation term's scale when the robots are closer than they
    start; farther apart it keeps FORMATION_SCALE. Refused with the paper's reward and
    outside its range; the CLI and the training env pass it to the task."""
    from app.rl.env import EnvConfig, WorldBatch
    from app.rl.train_cli import _parser, config_from_args

    a = np.zeros((1, 5))

    def formation(d_r, **kw):
        return _terms("precise", 0.01, 0.02, 0.4, a, a, d_r, distance_weight=0.5,
                      **kw)["formation"][0]
    assert formation(0.53, closing_scale=0.01) == pytest.approx(math.exp(-2.0))
    assert formation(0.53) == pytest.approx(math.exp(-0.02 / 0.03))
    assert formation(0.57, closing_scale=0.01) == pytest.approx(formation(0.57))
    assert formation(FORMATION_DISTANCE, closing_scale=0.01) == pytest.approx(1.0)
    closer = _terms("precise", 0.01, 0.02, 0.4, a, a, 0.53, distance_weight=0.5,
                    closing_scale=0.01)["total"][0]
    assert closer < _terms("precise", 0.01, 0.02, 0.4, a, a, 0.57, distance_weight=0.5,
                           closing_scale=0.01)["total"][0]
    for bad in (0.0, 0.2, float("nan")):
        with pytest.raises(ValueError, match="closing_scale"):
            TaskConfig(reward="precise", closing_scale=bad)
    with pytest.raises(ValueError, match="closing_scale"):
        TaskConfig(reward="paper", closing_scale=0.01)
    args = _parser().parse_args(["--distance-weight", "0.6", "--closing-scale", "0.01"])
    assert config_from_args(args).env.closing_scale == 0.01
    env = EnvConfig(num_envs=2, num_workers=1, closing_scale=0.01,
                    paths=[("s", P.straight(5.0, 0.005))])
    assert WorldBatch(env, np.arange(2)).task.config.closing_scale == 0.01
    # Its CLI errors: tests/test_rl.py test_train_flag_errors_are_one_line.


def test_balance_weight_keeps_the_payload_yaw_midway_between_the_robots():
    """--balance-weight: the precise reward's share that pays for the payload's yaw midway
    between the robots' (inputs 8 and 9 equal), computed by PathTask from the poses."""
    from app.task import BALANCE_SCALE, PathTask

    a = np.zeros((1, 5))

    def total(imbalance, b):
        return reward_terms("precise", e_c=np.array([0.01]), e_h=np.array([0.02]),
                            geo_cte=np.array([0.01]), geo_he=np.array([0.02]),
                            v_forward=np.array([0.4]), v_along=np.array([0.4]), action=a,
                            prev_action=a, d_r=np.array([0.55]), dropped=np.array([False]),
                            off_path=np.array([False]), imbalance=np.array([imbalance]),
                            balance_weight=b)["total"][0]
    assert total(0.0, 0.3) == pytest.approx(total(0.0, 0.0))
    assert total(0.26, 0.0) == pytest.approx(total(0.0, 0.0))
    lost = 1 - total(-0.26, 0.3) / total(0.0, 0.3)
    assert lost == pytest.approx(0.3 * (1 - math.exp(-0.26 / BALANCE_SCALE)))
    assert total(0.2, 0.3) < total(0.1, 0.3) < total(0.0, 0.3)
    with pytest.raises(ValueError, match="balance_weight"):
        TaskConfig(reward="paper", balance_weight=0.2)
    # From poses: a turn entered ego first (the payload stays with the follower) is
    # unbalanced by the ego's extra yaw; one with the robots yawed evenly is not.
    path = P.TrackedPath(P.straight(5.0, 0.005), "s")
    task = PathTask(path, 2, TaskConfig(reward="precise", balance_weight=0.5))
    poses = np.array([[[1.275, 0.0, 0.3], [0.725, 0.0, 0.0], [1.0, 0.0, 0.0]],
                      [[1.275, 0.0, 0.15], [0.725, 0.0, -0.15], [1.0, 0.0, 0.0]]])
    task.reset(poses, np.full(2, 0.5))
    r = task.evaluate(poses, np.full(2, 0.5), np.full(2, 0.02), np.zeros((2, 5)))
    assert r.reward_terms["balance"] == pytest.approx([math.exp(-0.3 / BALANCE_SCALE), 1.0])
    # The CLI refuses it with the paper's reward, in one line.
    proc = subprocess.run([sys.executable, "-m", "app", "train", "--reward", "paper",
                           "--balance-weight", "0.2"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "--balance-weight" in proc.stderr.strip().splitlines()[-1]


def test_one_action_pipeline_previous_action_is_what_was_sent():
    raw = np.array([[9.0, -9.0, np.nan, 0.1, np.inf]])
    sent = sanitize_action(raw)
    assert sent.tolist() == [[0.5, -1.0, 0.0, 0.1, 0.0]]
    applied = perturb_action(sent, 0.05, np.random.default_rng(0))
    assert not np.allclose(applied, sent) and (np.abs(applied) <= [0.5, 1, 0.5, 0.5, 1]).all()
    # An episode with action noise: the observation's previous action is the clean one.
    path = P.TrackedPath(P.straight(5.0, 0.005))
    ep = Episode(World(sim_config_for(path)), path, IdleController(),
                 TaskConfig(action_noise=0.05))
    step = ep.step(command=[0.3, 0.1, 0.3, 0.0, 0.1])
    assert np.allclose(step.result.obs[0, 3:8], [0.3, 0.1, 0.3, 0.0, 0.1])
    assert np.allclose(step.command, [0.3, 0.1, 0.3, 0.0, 0.1])


def _task_for(points):
    return PathTask(P.TrackedPath(points), 1, TaskConfig())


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
    start = P.TrackedPath(P.figure_eight(radius=2.0)).start_pose()
    x, y, yaw = start
    r = task.reset(_poses((x + 0.275, y, yaw), (x - 0.275, y, yaw), (x, y, yaw)),
                   np.array([0.55]))
    assert not r.success[0]
    assert r.nearest[0] < 10


def test_cross_track_error_unsigned_in_obs_signed_in_extra_and_the_preview():
    task = _task_for(P.straight(5.0, 0.005))
    for side in (1, -1):
        poses = _poses((1.275, 0.1 * side, 0), (0.725, 0.1 * side, 0), (1.0, 0.1 * side, 0))
        r = task.reset(poses, np.array([0.55]))
        assert r.paper_cte[0] == pytest.approx(0.1)
        assert r.obs[0, 2] == pytest.approx(0.1)  # the paper node's unsigned distance
        assert r.extra[0, 0] == pytest.approx(0.1 * side)
        # Path points 0.25 ... 1.5 m ahead, seen from the payload: ahead, on the other side.
        ahead = r.extra[0, 1:].reshape(4, 2)
        assert ahead[:, 0] == pytest.approx([0.25, 0.5, 1.0, 1.5], abs=0.006)
        assert ahead[:, 1] == pytest.approx([-0.1 * side] * 4)
    # Past the end the preview continues straight along the last tangent.
    end = _poses((5.175, 0, 0), (4.625, 0, 0), (4.9, 0, 0))
    r = task.reset(end, np.array([0.55]))
    assert r.extra[0, 1:].reshape(4, 2)[:, 0] == pytest.approx([0.25, 0.5, 1.0, 1.5], abs=0.01)


def test_episode_uses_the_task_and_reports_both_metrics():
    path = P.TrackedPath(P.straight(5.0, 0.005))
    ep = Episode(World(sim_config_for(path)), path, IdleController())
    for _ in range(5):
        step = ep.step()
    assert step.command.shape == (ACT_DIM,)
    s = ep.summary()
    assert s["samples"] == 5 and not s["dropped"] and not s["completed"]
    assert {"cte_rmse", "he_rmse", "geo_cte_rmse", "geo_he_rmse"} <= set(s)


def test_a_joined_path_answers_each_world_against_its_own_path():
    """One PathTask over worlds on different paths (what a training worker runs) gives
    each world what a PathTask on its own path gives: the same nearest waypoints and
    flags exactly, the same numbers to rounding (arc lengths are offset per part)."""
    paths = [P.TrackedPath(P.straight(3.0, 0.005)), P.TrackedPath(P.arc(0.8, math.pi, 0.1)),
             P.TrackedPath(P.figure_eight(1.5)), P.TrackedPath(P.lane_change())]
    joined = P.TrackedPath.joined(paths)
    part = np.array([0, 1, 2, 3, 1, 2, 0, 3])
    rng = np.random.default_rng(4)
    cfg = TaskConfig(reward="precise")
    own = [PathTask(paths[k], 1, cfg) for k in part]
    many = PathTask(joined, len(part), cfg, part=part)

    def poses_near(s):
        out = []
        for k, si in zip(part, s, strict=True):
            x, y, yaw = paths[k].pose_at(si)
            dx, dy, dyaw = rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 0.1)
            c, sn = math.cos(yaw), math.sin(yaw)
            pay = (x + dx, y + dy, yaw + dyaw)
            out.append([(pay[0] + 0.275 * c, pay[1] + 0.275 * sn, yaw),
                        (pay[0] - 0.275 * c, pay[1] - 0.275 * sn, yaw), pay])
        return np.array(out)

    s = np.zeros(len(part))
    z = np.full(len(part), 0.55)
    p0 = poses_near(s)
    got, want = [many.reset(p0, z)], [[t.reset(p0[i:i + 1], z[:1]) for i, t in enumerate(own)]]
    for step in range(1, 40):
        s = s + 0.1 * rng.uniform(0.5, 1.5, len(part))
        s = np.minimum(s, [paths[k].length for k in part])
        poses, act = poses_near(s), rng.uniform(-0.5, 0.5, (len(part), 5))
        time = np.full(len(part), 0.02 * step)
        got.append(many.evaluate(poses, z, time, act))
        want.append([t.evaluate(poses[i:i + 1], z[:1], time[:1], act[i:i + 1])
                     for i, t in enumerate(own)])
    assert any(r.success.any() for r in got)  # the ends were reached, per path
    for g, ws in zip(got, want, strict=True):
        for i, w in enumerate(ws):
            assert g.nearest[i] - joined.part_start[part[i]] == w.nearest[0]
            for flag in ("done", "success", "dropped", "off_path", "bad_distance", "timeout"):
                assert getattr(g, flag)[i] == getattr(w, flag)[0], flag
            for name in ("obs", "extra", "reward", "paper_cte", "geo_cte", "geo_he",
                         "progress"):
                np.testing.assert_allclose(getattr(g, name)[i], getattr(w, name)[0],
                                           rtol=0, atol=1e-12, err_msg=name)


def test_a_joined_path_refuses_queries_without_parts():
    joined = P.TrackedPath.joined([P.TrackedPath(P.straight(2.0)),
                                   P.TrackedPath(P.straight(3.0))])
    with pytest.raises(ValueError, match="part"):
        joined.nearest_index([0.5, 0.0])
    with pytest.raises(ValueError, match="part"):
        PathTask(joined, 2)
    with pytest.raises(ValueError, match="part must be in"):
        joined.nearest_index(np.zeros((1, 2)), part=[2])
    # A part's own waypoints only, even where another part's are nearer.
    far = joined.nearest_index(np.array([[2.9, 0.0]]), part=[0])
    assert far[0] == joined.part_stop[0] - 1


def test_speed_cap_pays_nothing_for_speed_beyond_it():
    """--speed-cap: the precise reward grows with speed along the path up to the cap and no
    further (the default cap, the ego's limit, is the reward as it was); refused outside its
    range and with the paper's reward; passed by the CLI and the training env to the task."""
    from app.rl.env import EnvConfig, WorldBatch
    from app.rl.train_cli import _parser, config_from_args
    from app.task import SPEED_CAP

    a = np.zeros((1, 5))

    def total(v, **cap):
        return reward_terms("precise", e_c=np.array([0.01]), e_h=np.array([0.02]),
                            geo_cte=np.array([0.01]), geo_he=np.array([0.02]),
                            v_forward=np.array([v]), v_along=np.array([v]), action=a,
                            prev_action=a, d_r=np.array([0.55]), dropped=np.array([False]),
                            off_path=np.array([False]), **cap)["total"][0]
    assert SPEED_CAP == 0.5 and total(0.6) == pytest.approx(total(0.5))
    assert total(0.45) == pytest.approx(total(0.45, speed_cap=0.5))
    assert total(0.45) > total(0.35)
    assert total(0.45, speed_cap=0.35) == pytest.approx(total(0.35, speed_cap=0.35))
    assert total(0.2, speed_cap=0.35) == pytest.approx(total(0.2))
    assert total(0.2) < total(0.35, speed_cap=0.35)
    assert total(-0.45, speed_cap=0.35) == pytest.approx(-total(0.35, speed_cap=0.35))
    for bad in (0.05, 0.6, float("nan")):
        with pytest.raises(ValueError, match="speed_cap"):
            TaskConfig(reward="precise", speed_cap=bad)
    with pytest.raises(ValueError, match="speed_cap"):
        TaskConfig(reward="paper", speed_cap=0.3)
    assert config_from_args(_parser().parse_args(["--speed-cap", "0.3"])).env.speed_cap == 0.3
    env = EnvConfig(num_envs=2, num_workers=1, speed_cap=0.3,
                    paths=[("s", P.straight(5.0, 0.005))])
    assert WorldBatch(env, np.arange(2)).task.config.speed_cap == 0.3


def test_episode_summary_reports_the_robot_distance_range():
    """eval's JSON (and validation's records) say how close the robots came, the failure
    the formation term is for: the follower held back opens the distance."""
    path = P.TrackedPath(P.straight(5.0, 0.005))
    ep = Episode(World(sim_config_for(path)), path, IdleController())
    start = float(ep.last.obs[0, 0])
    for _ in range(50):  # 1 s: the ego at 0.3 m/s, the follower at 0.1 (in the ego frame)
        ep.step(command=[0.3, 0.0, 0.1, 0.0, 0.0])
    out = ep.summary()
    assert out["robot_distance_min"] == pytest.approx(start, abs=0.01)
    assert out["robot_distance_max"] > start + 0.1
    assert out["robot_distance_max"] == pytest.approx(float(ep.last.obs[0, 0]), abs=1e-3)

def test_heading_weight_pays_for_the_heading_at_the_bars_scale():
    """--heading-weight: the precise reward's share that decays with |geo HE| over
    HEADING_SCALE (the paper HE does not enter it), refused with the paper's reward and
    passed by the CLI and the training env to the task."""
    from app.rl.env import EnvConfig, WorldBatch
    from app.task import HEADING_SCALE

    a = np.zeros((1, 5))

    def terms(geo_he, h, e_h=0.02):
        return reward_terms("precise", e_c=np.array([0.01]), e_h=np.array([e_h]),
                            geo_cte=np.array([0.01]), geo_he=np.array([geo_he]),
                            v_forward=np.array([0.4]), v_along=np.array([0.4]), action=a,
                            prev_action=a, d_r=np.array([0.55]), dropped=np.array([False]),
                            off_path=np.array([False]), heading_weight=h)
    assert terms(0.0, 0.5)["total"][0] == pytest.approx(terms(0.0, 0.0)["total"][0])
    for he in (0.03, -0.08):
        ratio = terms(he, 0.5)["total"][0] / terms(he, 0.0)["total"][0]
        assert ratio == pytest.approx(0.5 + 0.5 * math.exp(-abs(he) / HEADING_SCALE))
        assert terms(he, 0.5)["heading"][0] == pytest.approx(math.exp(-abs(he) / HEADING_SCALE))
    assert terms(0.03, 0.5, e_h=0.3)["total"][0] == pytest.approx(terms(0.03, 0.5)["total"][0])
    with pytest.raises(ValueError, match="heading_weight"):
        TaskConfig(reward="paper", heading_weight=0.2)
    with pytest.raises(ValueError, match="heading_weight"):
        TaskConfig(reward="precise", heading_weight=-0.1)
    env = EnvConfig(num_envs=2, num_workers=1, heading_weight=0.4,
                    paths=[("s", P.straight(5.0, 0.005))])
    assert WorldBatch(env, np.arange(2)).task.config.heading_weight == 0.4
    proc = subprocess.run([sys.executable, "-m", "app", "train", "--reward", "precise",
                           "--heading-weight", "1.5"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "--heading-weight" in proc.stderr.strip().splitlines()[-1]
