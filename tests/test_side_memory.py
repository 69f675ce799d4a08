"""The side of the path, remembered in the paper node's unused v_fx - v_fy (app/side.py).

The estimate is one function for numpy and torch; it survives the node's clip and comes back
as the node's inputs 5-6; training's action map and the exported network agree on it; and a
controller steering on it tracks as well as one told the true side, where the unsigned
error alone does not bring the pair back from both sides.
"""

from dataclasses import replace

import numpy as np
import onnxruntime as ort
import pytest
import torch

from app import paths as P
from app.control.base import Controller
from app.control.reactive import ReactiveConfig, reactive_action
from app.episode import Episode, sim_config_for
from app.layouts import actor_normalisation, mirror
from app.rl.env import EnvConfig, VecPathEnv
from app.rl.routes import VALIDATION, routes
from app.rl.train import PPOConfig, RslVecEnv, TrainConfig, build_algorithm
from app.side import (
    BAND,
    CONFIRM,
    SCALE,
    SIDE_MOTIONS,
    remembered,
    side_estimate,
    side_state,
    sideways_speed,
    split,
)
from app.sim.world import CONTROL_DT, World
from app.task import (
    ACTION_LIMITS,
    PREV_ACTION,
    TaskConfig,
    node_action_from_follower_speed,
    observation_noise,
    sanitize_action,
    yaw_rates_from_delta,
)


def _node_like_inputs(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = rng.normal(0.0, 0.1, (n, 17))
    obs[:, 0] += 0.55
    obs[:, 2] = np.abs(obs[:, 2])
    obs[:, 3] = rng.uniform(0.0, 0.5, n)
    obs[:, 5:7] = rng.uniform(-0.4, 0.4, (n, 2))
    obs[: n // 8, 5:7] = 0.0  # an episode's first step: the previous action is all zeros
    return obs


@pytest.mark.parametrize("motion", SIDE_MOTIONS)
def test_the_estimate_is_one_function_for_numpy_and_torch_and_survives_the_nodes_clip(motion):
    obs = _node_like_inputs(256)
    est = side_estimate(obs, motion)
    np.testing.assert_allclose(side_estimate(torch.as_tensor(obs), motion).numpy(), est,
                               atol=1e-12)
    assert np.all(np.abs(est) <= obs[:, 2] + 1e-12)  # e_c bounds it
    first = np.all(obs[:, 5:7] == 0.0, axis=1)
    np.testing.assert_array_equal(est[first], np.where(obs[first, 1] < 0, -1, 1) * obs[first, 2])
    half = np.random.default_rng(1).uniform(-0.6, 0.6, len(obs))
    v_fx, v_fy = split(half, est, float(ACTION_LIMITS[2]))
    sent = sanitize_action(np.stack([0 * half, 0 * half, v_fx, v_fy, 0 * half], axis=1))
    after = np.zeros_like(obs)
    after[:, PREV_ACTION] = sent  # what the node feeds back next step
    np.testing.assert_allclose(remembered(after), est, atol=1e-12)  # the clip left it alone
    inside = np.abs(half) <= ACTION_LIMITS[2] - 0.5 * SCALE * np.abs(est)
    np.testing.assert_allclose((v_fx + v_fy)[inside], 2 * half[inside], atol=1e-12)


def test_sensor_noise_leaves_the_previous_action_exact():
    x = np.tile(np.arange(17.0), (50, 1))
    noisy = observation_noise(x, 0.1, np.random.default_rng(0), exact=PREV_ACTION)
    np.testing.assert_array_equal(noisy[:, PREV_ACTION], x[:, PREV_ACTION])
    assert np.all(noisy[:, :3] != x[:, :3]) and np.all(noisy[:, 8:] != x[:, 8:])


def test_the_app_and_eval_add_no_noise_to_the_previous_action_either():
    path = P.TrackedPath(P.straight(4.0, 0.005), "straight")
    ctrl = _SideController("none")
    episode = Episode(World(sim_config_for(path, "S1", "mid", 0)), path, ctrl,
                      TaskConfig(obs_noise=0.05))
    for _ in range(5):
        episode.step(np.array([0.3, 0.1, 0.2, -0.1, 0.0]))
    given, clean = episode.control_input().obs, episode.last.obs[0]
    np.testing.assert_array_equal(given[PREV_ACTION], clean[PREV_ACTION])
    assert np.all(given[:3] != clean[:3])


def test_training_feeds_the_estimate_to_the_actor_and_back_through_the_sent_action():
    cfg = EnvConfig(num_envs=3, num_workers=1, layout="paper", follower_action="speed_side",
                    obs_noise=0.005, action_noise=0.02)
    env = VecPathEnv(cfg)
    try:
        assert env.num_obs == 18
        obs, _ = env.reset()
        rng = np.random.default_rng(0)
        for _ in range(30):
            np.testing.assert_allclose(obs[:, 17], side_estimate(obs[:, :17]), atol=1e-12)
            act = np.column_stack([np.full(3, 0.3), rng.normal(0, 0.3, 3), np.full(3, 0.3),
                                   np.zeros(3), rng.normal(0, 0.3, 3)])
            new, _, _, done, *_ = env.step(act)
            # The node's next inputs 5-6 carry this step's estimate (noise spares them).
            kept = ~done
            np.testing.assert_allclose(remembered(new[kept, :17]), obs[kept, 17], atol=1e-9)
            obs = new
    finally:
        env.close()


def test_a_delta_yaw_rate_policy_sends_the_last_yaw_rates_plus_its_own():
    """--yaw-rate delta in training: the w_e and w_f sent are the last ones sent (the
    inputs 4 and 7 the actor got, exact under sensor noise) plus the actor's, clipped; the
    speeds and the follower map are as with absolute yaw rates."""
    cfg = EnvConfig(num_envs=3, num_workers=1, layout="paper", follower_action="speed",
                    yaw_rate="delta", obs_noise=0.005, action_noise=0.02)
    env = VecPathEnv(cfg)
    try:
        obs, _ = env.reset()
        rng = np.random.default_rng(1)
        sent_w = []
        for _ in range(40):
            act = np.column_stack([np.full(3, 0.3), rng.normal(0.1, 0.3, 3), np.full(3, 0.3),
                                   np.zeros(3), rng.normal(0.1, 0.3, 3)])
            new, _, _, done, *_ = env.step(act)
            kept = ~done
            expected = np.clip(obs[:, [4, 7]] + act[:, [1, 4]], -1.0, 1.0)
            # The next inputs 4 and 7 are what was sent.
            np.testing.assert_allclose(new[kept][:, [4, 7]], expected[kept], atol=1e-12)
            sent_w.append(expected[kept])
            obs = new
        # The yaw rates walked far from any one step's output (a sum, not a copy).
        assert np.abs(np.concatenate(sent_w)).max() > 0.9
    finally:
        env.close()


def _speed_side_actor(seed: int = 0):
    cfg = TrainConfig(env=EnvConfig(num_envs=2, num_workers=1, layout="paper",
                                    follower_action="speed_side"),
                      ppo=PPOConfig(symmetric=True))
    env = VecPathEnv(cfg.env)
    try:
        alg = build_algorithm(RslVecEnv(env, cfg.env.time_limit), cfg)
    finally:
        env.close()
    torch.manual_seed(seed)
    with torch.no_grad():  # a trained-looking network: perturb every weight
        for p in alg.actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return alg


@pytest.mark.parametrize(("yaw_rate", "motion", "start"),
                         [("absolute", "heading", "guess"), ("delta", "heading", "guess"),
                          ("absolute", "midpoint", "guess"), ("absolute", "blend", "guess"),
                          ("absolute", "blend", "probation")])
def test_the_export_computes_the_estimate_itself_and_writes_it_back(tmp_path, yaw_rate,
                                                                    motion, start):
    """... with the card's side motion and side start (what it writes back is the memory:
    on probation, the estimate moved into its band), and with ``--yaw-rate delta`` adds the
    previous w_e, w_f (inputs 4 and 7) to the network's, as training's action map does
    (task.yaw_rates_from_delta)."""
    import json

    from app.rl.policy_export import export

    alg = _speed_side_actor()
    export(alg, tmp_path, "paper", "speed_side", yaw_rate, motion, start)
    card = json.loads((tmp_path / "layout.json").read_text())
    assert (card["side_motion"], card["side_start"]) == (motion, start)
    obs = _node_like_inputs(64, seed=3)
    est, memory = side_state(obs, motion, start)
    if start == "probation":  # the inputs hold guesses on probation, and some stay on it
        assert np.any(np.abs(remembered(obs)) >= BAND) and np.any(np.abs(memory) >= BAND)
    # The two motions differ on these inputs, by more than the export's float32 error below.
    assert np.abs(sideways_speed(obs, "heading") - sideways_speed(obs, "midpoint")).max() > 0.01
    other = "midpoint" if motion == "heading" else "heading"
    assert np.abs(est - side_estimate(obs, other)).max() > 1e-5
    offset, scale = actor_normalisation("paper", "speed_side")
    assert len(offset) == 18 and scale[17] == scale[2]
    with torch.no_grad():  # the network's own output on the 17 and the estimate
        raw = alg.actor({"policy": torch.as_tensor(np.column_stack([obs, est]),
                                                   dtype=torch.float32)}).numpy()
    if yaw_rate == "delta":
        raw = yaw_rates_from_delta(raw, obs)
        moved = raw[:, [1, 4]] - obs[:, [4, 7]]  # the added yaw rates are the inputs'
        assert np.abs(obs[:, [4, 7]]).mean() > 0.05 and np.abs(moved).mean() > 0.0
    expected = node_action_from_follower_speed(raw, obs, memory)
    sess = ort.InferenceSession(str(tmp_path / "policy.onnx"))
    assert [i.shape for i in sess.get_inputs()] == [[1, 17]]  # the node's input, unchanged
    onnx_out = np.concatenate([sess.run(None, {"obs": row[None].astype(np.float32)})[0]
                               for row in obs])
    # (float32 in the export, float64 here: a random network's outputs differ by 1e-4.)
    np.testing.assert_allclose(onnx_out, expected, atol=3e-4)
    np.testing.assert_allclose((onnx_out[:, 2] - onnx_out[:, 3]) / SCALE, memory, atol=2e-6)
    jit = torch.jit.load(str(tmp_path / "policy.pt"))
    with torch.no_grad():
        np.testing.assert_allclose(jit(torch.as_tensor(obs, dtype=torch.float32)).numpy(),
                                   onnx_out, atol=3e-4)
    # The estimate and the network mirror with the world (odd inputs flipped, the node's
    # v_fx and v_fy swapped: their difference is the estimate): the turn rates flip, and so
    # does what the export writes into v_fx - v_fy. (v_fx + v_fy does not: the node's
    # formula for the follower is not mirror-symmetric.)
    m = mirror("paper", "speed_side")
    mirrored = obs * np.array(m["obs_sign"][:17])
    mirrored[:, [5, 6]] = obs[:, [6, 5]]
    np.testing.assert_allclose(side_estimate(mirrored, motion, start), -est, atol=1e-12)
    out_m = np.concatenate([sess.run(None, {"obs": row[None].astype(np.float32)})[0]
                            for row in mirrored])
    np.testing.assert_allclose(out_m[:, [0, 1, 4]], onnx_out[:, [0, 1, 4]] * [1, -1, -1],
                               atol=3e-4)
    np.testing.assert_allclose(out_m[:, 2] - out_m[:, 3], -(onnx_out[:, 2] - onnx_out[:, 3]),
                               atol=2e-6)


class _SideController(Controller):
    """The reactive controller (the 17 inputs only) steering on a side of the path: the true
    one (``truth``), the estimate (``side_state`` with ``motion`` and ``start``, its memory
    carried from step to step as the node would carry it in v_fx - v_fy), or none (the
    unsigned e_c)."""

    name = "reactive-side"

    def __init__(self, mode: str, motion: str = "heading", start: str = "guess") -> None:
        self.mode, self.motion, self.start, self.config = mode, motion, start, ReactiveConfig()
        self.right: list[bool] = []

    def reset(self) -> None:
        self.carried = 0.0

    def act(self, inp):
        obs, truth = np.array(inp.obs, dtype=float), float(inp.extra[0])
        side = {"truth": truth, "none": None}.get(self.mode)
        if self.mode == "estimate":
            obs[5], obs[6] = 0.5 * SCALE * self.carried, -0.5 * SCALE * self.carried
            estimate, memory = side_state(obs, self.motion, self.start)
            side, self.carried = float(estimate), float(memory)
            if abs(truth) > 0.01:
                self.right.append(np.sign(side) == np.sign(truth))
        return reactive_action(np.asarray(inp.obs, dtype=float), self.config, side)


def _episode(path, mode: str, start=None):
    ctrl = _SideController(mode)
    config = sim_config_for(path, "S1", "mid", 0)
    if start is not None:
        config = replace(config, start=start)
    return Episode(World(config), path, ctrl, TaskConfig.for_evaluation(path)), ctrl


@pytest.mark.parametrize("offset", [0.1, -0.1])
def test_steering_on_the_estimate_brings_the_pair_back_from_either_side(offset):
    path = P.TrackedPath(P.straight(8.0, 0.005), "straight")
    episode, _ = _episode(path, "estimate", start=(0.6, offset, 0.0))
    # Aligned with the path, the first step guesses left: right for +0.1, wrong for -0.1,
    # which first steers away until the gap between e_c and the estimate flips it.
    # (The reactive controller is underdamped: it overshoots by 2-3 cm, then settles.)
    cte = []
    for _ in range(400):  # 8 s
        step = episode.step()
        assert not step.done
        cte.append(abs(step.result.geo_cte[0]))
    assert min(cte[150:]) < 0.005 and cte[-1] < 0.03 and max(cte) < 0.25
    # Steering on the unsigned error alone, the right-hand start goes the wrong way.
    if offset < 0:
        episode, _ = _episode(path, "none", start=(0.6, offset, 0.0))
        worst = max(abs(episode.step().result.geo_cte[0]) for _ in range(200))
        assert worst > 0.2


def test_steering_on_the_estimate_tracks_a_route_as_well_as_the_true_side():
    name, pts = routes(2, 0, VALIDATION, length=10.0)[1]  # dense turns, never trained on
    path = P.TrackedPath(pts, name)
    summary = {}
    for mode in ("truth", "estimate"):
        episode, ctrl = _episode(path, mode)
        summary[mode] = episode.run()
    assert summary["estimate"]["completed"] and not summary["estimate"]["dropped"]
    assert summary["estimate"]["cte_rmse"] <= 1.1 * summary["truth"]["cte_rmse"] + 0.002
    assert np.mean(ctrl.right) > 0.95  # the side, wherever the payload is over 1 cm off


def test_the_midpoint_motion_predicts_the_payloads_sideways_speed_through_a_turn():
    """Real physics, a dense 180-degree turn at 0.8 m steered on the true side: the pair
    crabs in the turn (the payload does not move along its own yaw), so ``heading``
    drifts by several cm/s there, while ``midpoint`` (the payload's centre as the midpoint
    of the robots, each moving along its own heading) follows the true sideways speed."""
    from app.rl.validate import u_turn

    episode, _ = _episode(P.TrackedPath(u_turn(lead=2.0), "u"), "truth")
    cte, obs = [], []
    while True:
        step = episode.step()
        cte.append(float(step.result.geo_cte[0]))
        obs.append(np.ravel(step.result.obs[0])[:17])
        if step.done:
            break
    assert episode.summary()["completed"]
    true = np.diff(cte)[25:] / CONTROL_DT  # the inputs at step k+1 hold the command of step k
    o = np.array(obs)[1:][25:]
    err = {m: sideways_speed(o, m) - true for m in SIDE_MOTIONS}
    rms = {m: float(np.sqrt(np.mean(e**2))) for m, e in err.items()}
    drift = {m: float(np.abs(np.convolve(e, np.ones(100) / 100, "valid")).max() * 2.0)
             for m, e in err.items()}  # the most it is off over any 2 s
    assert rms["midpoint"] < 0.01 and rms["midpoint"] < 0.25 * rms["heading"], rms
    assert drift["midpoint"] < 0.03 < drift["heading"], drift


def test_the_blend_motion_is_midpoint_in_line_heading_in_tight_turns_and_mirrors():
    """``blend``: the midpoint model while the robots' yaws are close (gentle arcs, where
    its prediction is right), the heading model once |yaw_e - yaw_f| (input 14) reaches a
    tight turn's, linear in between; numpy and torch alike, and odd under the mirror."""
    from app.side import BLEND_RANGE

    obs = _node_like_inputs(300, seed=5)
    low, high = BLEND_RANGE
    obs[:, 14] = np.linspace(-1.0, 1.0, len(obs))
    blend = sideways_speed(obs, "blend")
    heading, midpoint = sideways_speed(obs, "heading"), sideways_speed(obs, "midpoint")
    d = np.abs(obs[:, 14])
    np.testing.assert_allclose(blend[d <= low], midpoint[d <= low])
    np.testing.assert_allclose(blend[d >= high], heading[d >= high])
    mid = (d > low) & (d < high)
    share = (blend[mid] - midpoint[mid]) / (heading[mid] - midpoint[mid])
    np.testing.assert_allclose(share, (d[mid] - low) / (high - low))
    np.testing.assert_allclose(sideways_speed(torch.as_tensor(obs), "blend").numpy(), blend,
                               atol=1e-12)
    sign = np.asarray(mirror("paper", "speed_side")["obs_sign"][:17])
    np.testing.assert_allclose(sideways_speed(obs * sign, "blend"), -blend, atol=1e-12)
    with pytest.raises(ValueError, match="side motion 'crab'"):
        sideways_speed(obs, "crab")


def test_train_side_motion_reaches_the_card_the_export_and_resume(tmp_path):
    """``train --side-motion midpoint --side-start probation``: the card says so, the
    exported network predicts and carries its memory with them, exporting the checkpoint
    again keeps them, shipping it with another side start names both on the card (and its
    turn sweep and held-out routes from validate's files, refused in one line if they lack
    it), and resuming it as ``heading`` is refused in one line."""
    import json
    import subprocess
    import sys

    from app.rl.train import ROOT

    base = [sys.executable, "-m", "app", "train", "--iterations", "1", "--num-envs", "2",
            "--workers", "1", "--layout", "paper", "--follower-action", "speed_side",
            "--hidden-dims", "16,16", "--no-progress"]
    run = subprocess.run([*base, "--side-motion", "midpoint", "--side-start", "probation",
                          "--log-dir", str(tmp_path / "r")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    card = json.loads((tmp_path / "r" / "layout.json").read_text())
    assert (card["side_motion"], card["side_start"]) == ("midpoint", "probation")
    obs = _node_like_inputs(32, seed=5)
    sess = ort.InferenceSession(str(tmp_path / "r" / "policy.onnx"))
    out = np.concatenate([sess.run(None, {"obs": row[None].astype(np.float32)})[0]
                          for row in obs])
    np.testing.assert_allclose((out[:, 2] - out[:, 3]) / SCALE,
                               side_state(obs, "midpoint", "probation")[1], atol=2e-6)
    again = subprocess.run([sys.executable, "-m", "app.rl.policy_export",
                            str(tmp_path / "r" / "final.pt"), "--out", str(tmp_path / "a")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    card = json.loads((tmp_path / "a" / "layout.json").read_text())
    assert (card["side_motion"], card["side_start"]) == ("midpoint", "probation")
    assert "side_start_trained" not in card
    # Shipped with another side start: the same network, the card names both starts, and
    # the ONNX carries the memory of the start it was shipped with. The card's held-out
    # figures come from app.rl.validate's files (recorded rows of a turn sweep, summarised
    # as this policy's).
    from app.rl.validate import summarise

    recorded = ROOT / "policies" / "training_runs" / "paper_var4_s4_test_turns.jsonl"
    rows = json.loads(recorded.read_text().splitlines()[0])["results"][:6]
    sweep = summarise(str(tmp_path / "r" / "policy.pt"), "test_turns", rows)
    (tmp_path / "turns.jsonl").write_text(json.dumps(sweep) + "\n")
    ship = subprocess.run([sys.executable, "-m", "app.rl.ship", str(tmp_path / "r"),
                           "--export", "final", "--out", str(tmp_path / "s"), "--skip-table",
                           "--side-start", "guess", "--turns", str(tmp_path / "turns.jsonl"),
                           "--held-out", str(tmp_path / "turns.jsonl")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert ship.returncode == 0, ship.stderr[-2000:]
    shipped_card = json.loads((tmp_path / "s" / "policy.json").read_text())
    for field in ("turn_sweep", "held_out_routes"):
        assert shipped_card[field]["u_turns"] == sweep["u_turns"] == 6
        assert shipped_card[field]["cte_max_u_turn"] == sweep["cte_max_u_turn"]
        assert len(shipped_card[field]["per_episode"]) == 6
        assert shipped_card[field]["source"] == str(tmp_path / "turns.jsonl")
    # A figures file without this policy's summary: one line, exit 2, nothing shipped.
    for flag, text in (("--test", recorded.read_text()), ("--turns", "not json\n"),
                       ("--validation", recorded.read_text())):
        (tmp_path / "other.jsonl").write_text(text)
        bad = subprocess.run([sys.executable, "-m", "app.rl.ship", str(tmp_path / "r"),
                              "--export", "final", "--out", str(tmp_path / "n"),
                              "--skip-table", flag, str(tmp_path / "other.jsonl")],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert bad.returncode == 2 and flag in bad.stderr, bad.stderr[-2000:]
        assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
        assert not (tmp_path / "n").exists()
    lay = shipped_card["layout"]
    assert (lay["side_start"], lay["side_start_trained"]) == ("guess", "probation")
    sess = ort.InferenceSession(str(tmp_path / "s" / "policy.onnx"))
    shipped = np.concatenate([sess.run(None, {"obs": row[None].astype(np.float32)})[0]
                              for row in obs])
    np.testing.assert_allclose((shipped[:, 2] - shipped[:, 3]) / SCALE,
                               side_state(obs, "midpoint", "guess")[1], atol=2e-6)
    # Where no guess is on probation the two exports command the same.
    same = (np.abs(remembered(obs)) < BAND) & ((remembered(obs) != 0) | (obs[:, 2] < CONFIRM))
    assert same.sum() > 5 and (~same).sum() > 5
    np.testing.assert_allclose(shipped[same], out[same], atol=2e-6)
    assert not np.allclose(shipped[~same][:, 2] - shipped[~same][:, 3],
                           out[~same][:, 2] - out[~same][:, 3], atol=1e-3)
    # An export the run does not have: one line, exit 2.
    missing = subprocess.run([sys.executable, "-m", "app.rl.ship", str(tmp_path / "r"),
                              "--export", "export_9999", "--out", str(tmp_path / "m"),
                              "--skip-table"], cwd=ROOT, capture_output=True, text=True,
                             timeout=300)
    assert missing.returncode == 2 and "export_9999" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1, missing.stderr
    resume = subprocess.run([*base, "--resume", str(tmp_path / "r" / "final.pt"),
                             "--log-dir", str(tmp_path / "b")],
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert resume.returncode == 2 and "side_motion" in resume.stderr
    assert len(resume.stderr.strip().splitlines()) == 1, resume.stderr


def test_a_guess_on_probation_is_carried_in_its_band_until_the_payload_is_near_the_path():
    """``side_start="probation"``: the first step's guess, and the estimates after it, are
    written BAND further from zero (numpy and torch alike, odd under the mirror, through the
    node's clip) until e_c is under CONFIRM; read back, the band comes off; on probation
    the side flips once e_c exceeds twice the estimate by PROBATION_FLIP; off it, the
    estimate is ``guess``'s."""
    from app.side import FLIP, PROBATION_FLIP

    obs = _node_like_inputs(600, seed=7)
    obs[:, 2] = np.random.default_rng(8).uniform(0.0, 0.2, len(obs))
    obs[::4, 2] *= 0.06  # near the path: some of these end a probation
    rows = slice(100, 300)  # last step's guess on probation, within e_c of this step's
    prev = obs[rows, 2] * np.random.default_rng(10).uniform(-1.0, 1.0, 200)
    carried = SCALE * (prev + np.where(prev >= 0, BAND, -BAND))
    obs[rows, 5], obs[rows, 6] = obs[rows, 5] + 0.5 * carried, obs[rows, 5] - 0.5 * carried
    est, memory = side_state(obs, "blend", "probation")
    np.testing.assert_allclose([t.numpy() for t in side_state(torch.as_tensor(obs), "blend",
                                                              "probation")],
                               [est, memory], atol=1e-12)
    raw, z = remembered(obs), obs[:, 2]
    first, on = raw == 0, np.abs(raw) >= BAND
    assert first.sum() > 20 and on.sum() > 100 and (~first & ~on).sum() > 60
    assert np.all(np.abs(est) <= z + 1e-12)
    held = (first | on) & (z >= CONFIRM)
    assert held.sum() > 20 and (~held & (first | on)).sum() > 5  # both outcomes occur
    np.testing.assert_allclose(memory[held], est[held] + np.where(est[held] >= 0, BAND, -BAND))
    np.testing.assert_allclose(memory[~held], est[~held])
    # Off probation (and not a first step) it is the plain estimate.
    plain = ~first & ~on
    np.testing.assert_allclose(est[plain], side_estimate(obs[plain], "blend"))
    # On probation the band is taken off before predicting: the guess that one reads back.
    unbanded = obs[on].copy()
    unbanded[:, 5] -= 0.5 * SCALE * np.where(raw[on] >= 0, BAND, -BAND)
    unbanded[:, 6] += 0.5 * SCALE * np.where(raw[on] >= 0, BAND, -BAND)
    moved = remembered(unbanded) + CONTROL_DT * sideways_speed(unbanded, "blend")
    kept = ((np.abs(moved) <= z[on]) & (z[on] <= 2 * np.abs(moved) + PROBATION_FLIP)
            & (z[on] - np.abs(moved) <= FLIP))
    assert kept.sum() > 10 and (~kept).sum() > 10
    np.testing.assert_allclose(est[on][kept], moved[kept], atol=1e-12)
    flipped = (z[on] > 2 * np.abs(moved) + PROBATION_FLIP) & (z[on] - np.abs(moved) <= FLIP)
    assert flipped.sum() > 5  # a gap that plain estimates keep flips on probation
    np.testing.assert_allclose(est[on][flipped], -np.sign(moved[flipped]) * z[on][flipped])
    # Mirror: estimate and memory both change sign.
    m = np.asarray(mirror("paper", "speed_side")["obs_sign"][:17])
    mirrored = obs * m
    mirrored[:, [5, 6]] = obs[:, [6, 5]]
    est_m, memory_m = side_state(mirrored, "blend", "probation")
    np.testing.assert_allclose(est_m, -est, atol=1e-12)
    np.testing.assert_allclose(memory_m[est != 0], -memory[est != 0], atol=1e-12)
    # The node's clip leaves the band alone, and v_fx + v_fy is the follower's.
    half = np.random.default_rng(9).uniform(-0.3, 0.3, len(obs))
    v_fx, v_fy = split(half, memory, float(ACTION_LIMITS[2]))
    after = np.zeros_like(obs)
    after[:, PREV_ACTION] = sanitize_action(
        np.stack([0 * half, 0 * half, v_fx, v_fy, 0 * half], axis=1))
    np.testing.assert_allclose(remembered(after), memory, atol=1e-12)
    np.testing.assert_allclose(v_fx + v_fy, 2 * half, atol=1e-12)
    with pytest.raises(ValueError, match="side start 'trust'"):
        side_state(obs, "blend", "trust")


@pytest.mark.parametrize("offset", [-0.02, -0.03])
def test_a_wrong_first_guess_is_kept_2d_off_unless_it_is_on_probation(offset):
    """Real physics: started d right of a straight path, aligned with it, the first step
    guesses left (wrong). The ``blend`` motion predicts the return right, so with ``guess``
    the estimate keeps its 2d error and the controller settles the payload about 2d off
    the path (the gap stays under FLIP); on probation the gap flips the side early and the
    payload comes back onto the path."""
    path = P.TrackedPath(P.straight(8.0, 0.005), "straight")
    final = {}
    for start in ("guess", "probation"):
        ctrl = _SideController("estimate", "blend", start)
        config = replace(sim_config_for(path, "S1", "mid", 0), start=(0.6, offset, 0.0))
        episode = Episode(World(config), path, ctrl, TaskConfig.for_evaluation(path))
        cte = []
        for _ in range(400):  # 8 s
            step = episode.step()
            assert not step.done
            cte.append(abs(step.result.geo_cte[0]))
        final[start] = float(np.mean(cte[-50:]))
        if start == "probation":
            assert max(cte) < -offset + 0.03  # a short detour before the flip
    assert final["guess"] > 1.5 * abs(offset), final
    assert final["probation"] < 0.005, final
