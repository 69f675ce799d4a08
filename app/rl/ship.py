"""Ship a trained policy into ``policies/``: TorchScript, ONNX, the JSON card, the curve.

``python -m app.rl.ship RUN_DIR [--checkpoint model_N.pt]`` loads the checkpoint into the
same runner the training used, exports it, runs ``table`` for the policy and writes the card
(observation layout, action scales, config, samples and wall-clock, git commit, results).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from app.task import ACTION_LIMITS, ACTION_NAMES, OBS_NAMES

ROOT = Path(__file__).resolve().parents[2]
POLICIES = ROOT / "policies"


def _curve(run: Path) -> list[dict]:
    rows = []
    with open(run / "curve.jsonl") as f:
        for line in f:
            try:
                rows.append(json.loads(line))
            except ValueError:
                pass
    return rows


def plot_curve(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["env_steps"] / 1e6 for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, key, label in zip(axes, ("mean_reward", "mean_episode_length", "success_rate"),
                              ("mean episode return", "mean episode length (steps)",
                               "episodes reaching the goal"), strict=True):
        ax.plot(steps, [r[key] for r in rows], lw=1)
        ax.set_xlabel("env steps (millions)")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    wall = rows[-1]["wall_s"] / 60 if rows else 0
    fig.suptitle(f"PPO on two CPU cores: {steps[-1]:.1f} M steps in {wall:.0f} min", y=1.02)
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def export_checkpoint(run: Path, checkpoint: Path, out: Path) -> None:
    """Rebuild the runner with a one-world env and export the checkpoint."""
    from rsl_rl.runners import OnPolicyRunner

    from app.rl.env import EnvConfig, VecPathEnv
    from app.rl.train import PPOConfig, RslVecEnv, export

    env = VecPathEnv(EnvConfig(num_envs=1, num_workers=1))
    try:
        runner = OnPolicyRunner(RslVecEnv(env, 60.0), PPOConfig().runner_cfg(), None, "cpu")
        runner.load(str(checkpoint))
        out.mkdir(parents=True, exist_ok=True)
        export(runner, out)
    finally:
        env.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.rl.ship", description=__doc__)
    p.add_argument("run", help="training run folder (runs/...)")
    p.add_argument("--checkpoint", help="checkpoint in the run (default: final.pt or latest)")
    p.add_argument("--skip-table", action="store_true")
    args = p.parse_args(argv)
    run = Path(args.run)
    if args.checkpoint:
        ckpt = run / args.checkpoint
    elif (run / "final.pt").exists():
        ckpt = run / "final.pt"
    else:
        ckpt = max(run.glob("model_*.pt"), key=lambda f: int(f.stem.split("_")[1]))
    import torch

    iteration = int(torch.load(str(ckpt), map_location="cpu", weights_only=False)["iter"])
    rows = [r for r in _curve(run) if r["iteration"] <= iteration]
    export_checkpoint(run, ckpt, POLICIES)
    shutil.copy(ckpt, POLICIES / "checkpoint.pt")
    plot_curve(rows, POLICIES / "training_curve.png")
    config = json.loads((run / "config.json").read_text()) if (run / "config.json").exists() \
        else {}
    results = {}
    if not args.skip_table:
        from app.evaluate import table_main

        table_main(["--controller", "policy", "--policy", str(POLICIES / "policy.pt"),
                    "--out", str(POLICIES / "table_policy.json"), "--no-progress"])
        results = json.loads((POLICIES / "table_policy.json").read_text())["results"]
    from app.rl.train import git_commit

    last = rows[-1] if rows else {}
    card = {
        "name": "diablo-pair PPO",
        "files": {"torchscript": "policy.pt", "onnx": "policy.onnx",
                  "checkpoint": "checkpoint.pt", "curve": "training_curve.png"},
        "observation": list(OBS_NAMES),
        "observation_notes": "17 floats in the paper's ONNX-node order; cross_track_error is "
                             "the paper's nearest-waypoint distance signed + when the payload "
                             "is left of the path; angles wrapped to [-pi, pi]; SI units.",
        "action": list(ACTION_NAMES),
        "action_limits": ACTION_LIMITS.tolist(),
        "action_notes": "ego body twist (m/s, rad/s) and the follower twist relative to the "
                        "ego in the ego frame; the follower's body twist is Ad(T_EF)^-1 of it "
                        "(paper eq. 4); outputs are clamped to the limits by the caller.",
        "onnx": {"input": "obs", "input_shape": [1, 17], "output": "actions",
                 "output_shape": [1, 5], "dtype": "float32"},
        "config": config,
        "training": {"iteration": iteration, "env_steps": last.get("env_steps", 0),
                     "wall_clock_s": round(last.get("wall_s", 0.0), 1),
                     "env_steps_per_s": round(last.get("env_steps", 0)
                                              / max(last.get("wall_s", 1.0), 1e-9), 1),
                     "machine": "2 CPU cores, no GPU", "checkpoint": ckpt.name},
        "git_commit": git_commit(),
        "results": results,
    }
    (POLICIES / "policy.json").write_text(json.dumps(card, indent=1))
    print(f"shipped {ckpt} -> {POLICIES}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
