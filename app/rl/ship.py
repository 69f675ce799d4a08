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


def plot_curve(runs: dict[str, list[dict]], out: Path, shipped: tuple[str, int] | None = None
               ) -> None:
    """One line per run (label -> curve rows); ``shipped`` marks (label, iteration)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, key, label in zip(axes, ("mean_reward", "mean_episode_length", "success_rate"),
                              ("mean episode return", "mean episode length (steps)",
                               "ended episodes that reached the goal"), strict=True):
        for name, rows in runs.items():
            ax.plot([r["env_steps"] / 1e6 for r in rows], [r[key] for r in rows], lw=1,
                    label=name)
            if shipped and shipped[0] == name:
                hit = [r for r in rows if r["iteration"] == shipped[1]]
                if hit:
                    ax.axvline(hit[0]["env_steps"] / 1e6, color="k", ls="--", lw=0.8)
        ax.set_xlabel("PPO env steps (millions)")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("PPO on two CPU cores (dashed: the shipped checkpoint)", y=1.02)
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
    p.add_argument("--compare", help="another run (e.g. PPO from scratch) to plot and cite")
    p.add_argument("--selection", default="",
                   help="how the checkpoint was chosen (goes into the card)")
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
    all_rows = _curve(run)
    rows = [r for r in all_rows if r["iteration"] <= iteration]
    export_checkpoint(run, ckpt, POLICIES)
    shutil.copy(ckpt, POLICIES / "checkpoint.pt")
    curves = {f"{run.name} (shipped run)": all_rows}
    compare = {}
    if args.compare:
        cmp_rows = _curve(Path(args.compare))
        curves[f"{Path(args.compare).name} (from scratch)"] = cmp_rows
        last_cmp = cmp_rows[-1]
        compare = {"run": Path(args.compare).name, "iterations": last_cmp["iteration"] + 1,
                   "env_steps": last_cmp["env_steps"], "wall_clock_s": round(
                       last_cmp["wall_s"], 1), "final_mean_episode_length":
                   last_cmp["mean_episode_length"], "final_success_rate":
                   last_cmp["success_rate"]}
    plot_curve(curves, POLICIES / "training_curve.png", (f"{run.name} (shipped run)", iteration))
    imitation = json.loads((run / "imitation.json").read_text()) \
        if (run / "imitation.json").exists() else None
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
    warm_s = imitation["wall_s"] if imitation else 0.0
    ppo_s = last.get("wall_s", 0.0)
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
        "training": {"iteration": iteration, "env_steps": last.get("env_steps", 0)
                     + (imitation["samples"] if imitation else 0),
                     "ppo_env_steps": last.get("env_steps", 0),
                     "demonstration_steps": imitation["samples"] if imitation else 0,
                     "wall_clock_s": round(warm_s + ppo_s, 1),
                     "warm_start_wall_s": round(warm_s, 1), "ppo_wall_s": round(ppo_s, 1),
                     "ppo_env_steps_per_s": round(last.get("env_steps", 0)
                                                  / max(ppo_s, 1e-9), 1),
                     "warm_start": imitation, "selection": args.selection,
                     "machine": "2 CPU cores, no GPU", "checkpoint": ckpt.name,
                     "run_iterations": all_rows[-1]["iteration"] + 1 if all_rows else 0},
        "from_scratch": compare,
        "git_commit": git_commit(),
        "results": results,
    }
    (POLICIES / "policy.json").write_text(json.dumps(card, indent=1))
    print(f"shipped {ckpt} -> {POLICIES}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
