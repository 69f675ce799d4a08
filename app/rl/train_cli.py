"""``python -m app train``'s command line: flags -> :class:`~app.rl.train.TrainConfig`, with
one-line errors for bad flags, then :func:`~app.rl.train.train`."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from app.cli import EXIT_INTERRUPTED, terminate_on_signals
from app.layouts import LAYOUTS, mirror
from app.paths import straight
from app.rl import train as T
from app.rl.env import PATH_DRAWS, TRAINING_ROUTES, EnvConfig, training_paths
from app.rl.imitation import ImitationConfig
from app.rl.train import ROOT, PPOConfig, TrainConfig, resume_mismatch, train
from app.side import SIDE_MOTIONS, SIDE_STARTS
from app.task import (
    CLOSING_SCALE_RANGE,
    FAILURE_PENALTY_RANGE,
    FOLLOWER_ACTIONS,
    REWARDS,
    SPEED_CAP_RANGE,
    YAW_RATES,
    TaskConfig,
    precise_settings,
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m app train", description=T.__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iterations", type=int, default=TrainConfig.iterations,
                   help="PPO iterations of this run (with --resume: that many more)")
    p.add_argument("--num-envs", type=int, default=EnvConfig.num_envs)
    p.add_argument("--workers", type=int, default=EnvConfig.num_workers,
                   help="worker processes stepping the worlds (C MuJoCo; --backend warp "
                        "steps all of them as one batch in this process)")
    p.add_argument("--backend", choices=("mujoco", "warp"), default=EnvConfig.backend,
                   help="physics engine: C MuJoCo, or MuJoCo Warp (pip install -e '.[gpu]')")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--layout", choices=tuple(LAYOUTS), default=EnvConfig.layout,
                   help="the actor's inputs: the paper node's 17, or 'preview' (26)")
    p.add_argument("--paths", choices=("routes", "straight"), default="routes",
                   help="training paths: generated routes (default), or a straight line (the "
                        "sanity task: PPO must solve it in minutes)")
    _training_set_flags(p)
    _task_flags(p)
    p.add_argument("--obs-noise", type=float, default=EnvConfig.obs_noise)
    p.add_argument("--action-noise", type=float, default=EnvConfig.action_noise)
    p.add_argument("--log-dir", default=None, help="default runs/<timestamp>")
    p.add_argument("--resume", help="checkpoint (.pt) to continue from: its weights, "
                   "optimiser, iteration and std schedule; --iterations and --max-minutes "
                   "are then what is left of the run")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--warm-start", action="store_true",
                   help="behaviour-clone the reactive teacher before PPO (app/rl/imitation.py)")
    p.add_argument("--demo-steps", type=int, default=ImitationConfig.steps,
                   help="control steps per worker of teacher demonstrations")
    p.add_argument("--critic-warmup", type=int, default=30,
                   help="PPO iterations with the actor frozen after a warm start")
    p.add_argument("--learning-rate", type=float, default=PPOConfig.learning_rate)
    p.add_argument("--schedule", choices=("adaptive", "fixed"), default=PPOConfig.schedule)
    p.add_argument("--entropy", type=float, default=PPOConfig.entropy_coef)
    p.add_argument("--std-scale", type=float, default=1.0,
                   help="scale the initial action std (e.g. 0.5 to fine-tune a warm start)")
    p.add_argument("--std-final", type=float, default=None,
                   help="anneal the action std (not learned) linearly to this fraction of its "
                        "initial value over the run (default: rsl-rl learns the std)")
    p.add_argument("--std-anneal-end", type=float, default=PPOConfig.std_anneal_end,
                   help="with --std-final: the fraction of the run by which the std reaches "
                        "its final value, then stays there (default 1: the end of the run)")
    p.add_argument("--symmetric", action="store_true",
                   help="a mirror-symmetric actor: left turns answered as mirrored right ones "
                        "(preview layout, or paper with --follower-action speed)")
    p.add_argument("--save-interval", type=int, default=PPOConfig.save_interval)
    p.add_argument("--gamma", type=float, default=PPOConfig.gamma,
                   help="the discount (default the paper's 0.99: a 2 s horizon at 50 Hz)")
    p.add_argument("--hidden-dims", type=_hidden_dims, default=PPOConfig.hidden_dims,
                   metavar="N,N,...", help="the actor's and critic's hidden layers "
                   "(default the paper's 512,256,128); smaller makes each update cheaper")
    p.add_argument("--learner-threads", type=int, default=TrainConfig.learner_threads,
                   help="torch threads for the PPO update (the workers wait meanwhile); more "
                        "than 1 only on cores nothing else uses")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop after this much wall time (checkpoint and export as at the end)")
    return p


def _training_set_flags(p: argparse.ArgumentParser) -> None:
    """The flags that choose the training paths and payloads."""
    p.add_argument("--routes", type=int, default=TRAINING_ROUTES, metavar="N",
                   help="generated training routes (app/rl/routes.py random_pieces, the "
                        "training seed stream); with --paths routes")
    p.add_argument("--reversal-routes", type=int, default=0, metavar="N",
                   help="add N generated routes of back-to-back arcs of opposite curvature at "
                        "0.8-1.5 m radius (app/rl/routes.py reversal_pieces) to the "
                        "training routes; with --paths routes")
    p.add_argument("--u-turn-routes", type=int, default=0, metavar="N",
                   help="add N generated serpentines of 180-degree turns at 0.8-1.2 m radius, "
                        "half of them at 0.1 m spacing (app/rl/routes.py u_turn_pieces), to "
                        "the training routes; with --paths routes")
    p.add_argument("--path-draw", choices=PATH_DRAWS, default=EnvConfig.path_draw,
                   help="which path an episode follows: world (world i always path i mod "
                        "the set's size, so the set may not outnumber --num-envs) or episode "
                        "(each reset draws one, so any number of paths is driven)")
    p.add_argument("--s2-fraction", type=float, default=EnvConfig.s2_fraction,
                   metavar="SHARE", help="share of training episodes with an S2-like payload "
                                         "(1.0 x 0.08 x 0.2 m, jittered)")
    p.add_argument("--edge-heights", type=float, default=EnvConfig.edge_height_fraction,
                   metavar="SHARE", help="share of training episodes at exactly the max or "
                   "mid leg height (0.27 or 0.14 m, as eval and the app's presets), not "
                   "uniformly between them")


def _task_flags(p: argparse.ArgumentParser) -> None:
    """The reward's and the policy's action flags."""
    p.add_argument("--reward", choices=REWARDS, default=EnvConfig.reward)
    p.add_argument("--distance-weight", type=float, default=EnvConfig.distance_weight,
                   help="precise reward: this share of it (0..1) holds the robots' distance "
                        "near the 0.55 m they start at (app/reward.py reward_terms)")
    p.add_argument("--balance-weight", type=float, default=EnvConfig.balance_weight,
                   help="precise reward: this share of it (0..1) keeps the payload's yaw "
                        "midway between the robots' (app/reward.py reward_terms)")
    p.add_argument("--heading-weight", type=float, default=EnvConfig.heading_weight,
                   help="precise reward: this share of it (0..1) pays for the payload's "
                        "heading at the 0.05 rad scale (app/reward.py reward_terms)")
    p.add_argument("--closing-scale", type=float, default=EnvConfig.closing_scale,
                   metavar="M", help="precise reward with --distance-weight: the formation "
                        "term's scale (m) when the robots are closer than the 0.55 m they "
                        f"start at ({CLOSING_SCALE_RANGE[0]}-{CLOSING_SCALE_RANGE[1]}; "
                        "default the same 0.03 m as farther apart): smaller keeps them off "
                        "the 0.5 m limit")
    p.add_argument("--speed-cap", type=float, default=EnvConfig.speed_cap, metavar="M_PER_S",
                   help="precise reward: it pays for speed along the path up to this "
                        f"({SPEED_CAP_RANGE[0]}-{SPEED_CAP_RANGE[1]} m/s; default the ego's "
                        "limit), so the policy learns to carry the payload at about it")
    p.add_argument("--failure-penalty", type=float, default=EnvConfig.failure_penalty,
                   metavar="COST", help="precise reward: the cost of the step that fails (a "
                   "drop, off the path, the robots' distance; "
                   f"{FAILURE_PENALTY_RANGE[0]:g}-{FAILURE_PENALTY_RANGE[1]:g}, default "
                   f"{EnvConfig.failure_penalty:g})")
    p.add_argument("--bumps", type=float, default=EnvConfig.bump_fraction, metavar="SHARE",
                   help="this share (0..1) of training episodes gets one or two bumps across "
                        "the path ahead (1-3 cm high, 1.2-2 m long, skewed up to 0.15 rad)")
    p.add_argument("--follower-action", choices=FOLLOWER_ACTIONS, default="relative",
                   help="the policy's follower output: its twist relative to the ego (the "
                        "node's v_fx, v_fy, w_f), or its forward speed, mapped to the node's "
                        "outputs inside the exported network (paper layout; well-conditioned "
                        "in tight left turns, where the node's formula nears its singularity); "
                        "speed_side: that, and the side of the path remembered in the node's "
                        "unused v_fx - v_fy (app/side.py)")
    p.add_argument("--side-motion", choices=SIDE_MOTIONS, default=EnvConfig.side_motion,
                   help="speed_side: how the side estimate predicts the payload's sideways "
                        "motion (app/side.py): along the payload's heading, or as the "
                        "midpoint of the two robots, each along its own heading, or blend: "
                        "midpoint, turning into heading in tight turns")
    p.add_argument("--side-start", choices=SIDE_STARTS, default=EnvConfig.side_start,
                   help="speed_side: how the first step's guess of the side is held "
                        "(app/side.py): like any estimate, or on probation (flipped once e_c "
                        "exceeds twice the estimate by 1 cm) until e_c is under 7 mm")
    p.add_argument("--yaw-rate", choices=YAW_RATES, default=EnvConfig.yaw_rate,
                   help="delta: the policy outputs the change of w_e and w_f from the last "
                        "command (added back inside the exported network; with "
                        "--follower-action speed or speed_side), so a steady turn needs no "
                        "heading error; their initial std is a quarter of absolute's")


def _hidden_dims(text: str) -> tuple[int, ...]:
    """``--hidden-dims 256,128,64``: 1 to 4 layers of 8 to 2048 units."""
    try:
        dims = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated whole numbers, got "
                                         f"{text!r}") from None
    if not 1 <= len(dims) <= 4 or not all(8 <= d <= 2048 for d in dims):
        raise argparse.ArgumentTypeError(f"1 to 4 layers of 8 to 2048 units, got {text!r}")
    return dims


# --yaw-rate delta: the yaw rates' exploration noise adds up from step to step, so it
# starts at a quarter of the absolute outputs' (0.05 rad/s per step, not 0.2).
DELTA_YAW_STD_SCALE = (1.0, 0.25, 1.0, 1.0, 0.25)
EXTRA_ROUTES = ("reversal_routes", "u_turn_routes")  # the training-only streams' flags
MAX_EXTRA_ROUTES = 200  # per training-only stream; each is a 14 m path the workers hold and search
MAX_ROUTES = 300


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    path_set = {}  # EnvConfig's own: the usual training paths
    if args.paths == "straight":
        path_set = {"paths": [("straight_20m", straight(20.0))], "lateral_offset": 0.05,
                    "heading_offset": 0.05}
    else:
        path_set = {"paths": training_paths(count=args.routes, reversals=args.reversal_routes,
                                            u_turns=args.u_turn_routes)}
    return TrainConfig(
        iterations=args.iterations, seed=args.seed,
        env=EnvConfig(num_envs=args.num_envs, num_workers=args.workers, seed=args.seed,
                      layout=args.layout, reward=args.reward, **precise_settings(args),
                      bump_fraction=args.bumps, s2_fraction=args.s2_fraction,
                      edge_height_fraction=args.edge_heights, path_draw=args.path_draw,
                      obs_noise=args.obs_noise,
                      action_noise=args.action_noise, backend=args.backend,
                      follower_action=args.follower_action, yaw_rate=args.yaw_rate,
                      side_motion=args.side_motion, side_start=args.side_start,
                      **path_set),
        ppo=PPOConfig(learning_rate=args.learning_rate, schedule=args.schedule,
                      entropy_coef=args.entropy, save_interval=args.save_interval,
                      init_std=tuple(v * args.std_scale * (k if args.yaw_rate == "delta"
                                                           else 1.0)
                                     for v, k in zip(PPOConfig.init_std, DELTA_YAW_STD_SCALE,
                                                     strict=True)),
                      std_final=args.std_final, std_anneal_end=args.std_anneal_end,
                      symmetric=args.symmetric,
                      hidden_dims=args.hidden_dims, gamma=args.gamma),
        warm_start=args.warm_start,
        imitation=ImitationConfig(steps=args.demo_steps, seed=args.seed, workers=args.workers,
                                  envs_per_worker=max(1, args.num_envs // args.workers)),
        critic_warmup=args.critic_warmup if args.warm_start else 0,
        max_minutes=args.max_minutes, learner_threads=args.learner_threads)


def _check_training_set(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The flags that choose the training paths and worlds."""
    extra = {f"--{name.replace('_', '-')}": getattr(args, name) for name in EXTRA_ROUTES}
    for flag, count in extra.items():
        if not 0 <= count <= MAX_EXTRA_ROUTES:
            p.error(f"{flag}: must be 0 to {MAX_EXTRA_ROUTES}")
    if not 1 <= args.routes <= MAX_ROUTES:
        p.error(f"--routes: must be 1 to {MAX_ROUTES}")
    chosen = ([] if args.routes == TRAINING_ROUTES else ["--routes"]) + [
        flag for flag, count in extra.items() if count]
    if chosen and args.paths != "routes":
        p.error(f"{chosen[0]}: sets the generated routes (--paths routes)")
    paths = 2 + args.routes + sum(extra.values())  # and the paper's path, mirrored
    # (the usual set keeps small test runs possible)
    if chosen and paths > args.num_envs and args.path_draw == "world":
        p.error(f"{chosen[0]}: {paths} training paths for {args.num_envs} worlds (world i "
                f"follows path i mod {paths}, so some would never be driven); raise "
                "--num-envs or give --path-draw episode")
    for flag in ("bumps", "s2_fraction", "edge_heights"):
        if not 0.0 <= getattr(args, flag) <= 1.0:  # also refuses nan
            p.error(f"--{flag.replace('_', '-')}: must be a share in 0..1")


def main(argv: list[str]) -> int:
    p = _parser()
    args = p.parse_args(argv)
    for flag in ("iterations", "num_envs", "workers", "save_interval", "learner_threads"):
        if getattr(args, flag) < 1:
            p.error(f"--{flag.replace('_', '-')}: must be >= 1")
    if args.seed < 0:
        p.error("--seed: must be >= 0")
    if args.follower_action != "relative" and args.layout != "paper":
        p.error(f"--follower-action {args.follower_action}: for the paper layout (its node's "
                "formula) only")
    if args.yaw_rate == "delta" and args.follower_action not in ("speed", "speed_side"):
        p.error("--yaw-rate delta: with --follower-action speed or speed_side (its head adds "
                "the previous yaw rates back inside the exported network)")
    if args.side_start != EnvConfig.side_start and args.follower_action != "speed_side":
        p.error(f"--side-start {args.side_start}: with --follower-action speed_side (the "
                "guess it holds is that action's)")
    if args.side_motion != EnvConfig.side_motion and args.follower_action != "speed_side":
        p.error(f"--side-motion {args.side_motion}: with --follower-action speed_side (the "
                "estimate it predicts is that action's)")
    if args.symmetric:
        try:
            mirror(args.layout, args.follower_action)
        except ValueError as exc:
            p.error(f"--symmetric: {exc}")
    try:  # the task's own check of the weights and the reward they go with
        TaskConfig(reward=args.reward, **precise_settings(args))
    except ValueError as exc:
        name, why = str(exc).split(": ", 1)
        p.error(f"--{name.replace('_', '-')}: {why}")
    _check_training_set(p, args)
    if not 0.9 <= args.gamma < 1.0:  # also refuses nan
        p.error("--gamma: must be in [0.9, 1)")
    if args.std_final is not None and not 0.0 < args.std_final <= 1.0:
        p.error("--std-final: must be in (0, 1]")
    if not 0.0 < args.std_anneal_end <= 1.0:  # also refuses nan
        p.error("--std-anneal-end: must be in (0, 1]")
    if args.std_anneal_end != 1.0 and args.std_final is None:
        p.error("--std-anneal-end: needs --std-final (a learned std has no schedule)")
    resume = Path(args.resume) if args.resume else None
    if resume is not None and not resume.is_file():
        p.error(f"--resume: no checkpoint at {resume}")
    log_dir = Path(args.log_dir or ROOT / "runs" / time.strftime("%Y%m%d-%H%M%S"))
    config = config_from_args(args)
    if resume is not None and (why := resume_mismatch(resume, config)):
        p.error(f"--resume: {why}")
    with terminate_on_signals():  # SIGTERM stops it like Ctrl+C: final.pt is written
        summary = train(config, log_dir, resume, progress=not args.no_progress)
    print(json.dumps(summary))
    if summary["stopped"].startswith("interrupted"):
        print(f"training {summary['stopped']} after iteration {summary['last_iteration']}; "
              f"saved {summary['checkpoint']}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0
