"""Ship a trained policy: ``python -m app.rl.ship RUN --export export_N --out policies``.

Copies the chosen export of a training run (TorchScript, ONNX, its layout) and checkpoint
into the output folder, plots the run's curve, runs ``table`` for it and writes the card
``policy.json``: the observation layout and its normalisation, the follower conversion, the
reward, the training command and config, samples and wall-clock, how the checkpoint was
chosen (held-out validation), the git commit and the results.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from app.side import SIDE_STARTS
from app.task import ACTION_LIMITS, ACTION_NAMES, FAILURE_PENALTY, FORMATION_SCALE, SPEED_CAP

ROOT = Path(__file__).resolve().parents[2]

COLLAPSE_NOTE = (
    "PPO fine-tuning used to collapse (return 1195 -> 170 at a fixed lr of 1e-5). Cause: "
    "rsl-rl's running observation normaliser. As tracking improved, the running std of the "
    "error inputs shrank, the normalised inputs grew, the policy's effective feedback gains "
    "rose and it destabilised, dropping the payload; with the normaliser frozen the same "
    "resumed run did not collapse (issue 10's measurement). Policies here use a fixed "
    "normalisation (layout.normalisation), exported with the network, and a test checks that "
    "PPO updates never change it.")

LAYOUT_LIMITS = {
    "paper": (
        "The paper's 17 inputs do not say which side of the path the payload is on: e_c is "
        "unsigned, e_h is measured against the nearest segment, and the other inputs are the "
        "formation's own relative poses. A payload d outside an arc of radius R and one d "
        "inside an arc of radius R + 2d, both aligned with the path, give the same 17 numbers "
        "but need opposite corrections, and the node is memoryless (no state but the previous "
        "action). So a policy for this layout without memory can hold a heading and "
        "anticipate turns, but "
        "cannot steer back from a known side: an offset that builds up on a long arc (a "
        "heading lag of a few hundredths of a radian) is not corrected, which is where its "
        "CTE is largest (Table I's constant-curvature paths, the paper's own 0.23-0.28 m "
        "there). Measured (tests/test_side_of_path.py): aligned with a straight path at an "
        "offset d, the 17 inputs are the same for +d and -d, and a mirror-symmetric actor "
        "then commands no turn at all (w_e = w_f = 0), so the offset is an equilibrium: "
        "started 0.05 or 0.1 m to either side of a straight path (S1, mid height), a policy "
        "without memory (the card shipped until 2026-12-22, --follower-action speed) still "
        "held it 10 s later (0.100 -> 0.098-0.102 m). The preview layout adds the signed "
        "error and the path ahead for that reason. The node uses only v_fx + v_fy and feeds "
        "the clipped v_fx and v_fy back as inputs 5 and 6, so v_fx - v_fy is a one-number "
        "memory the node already carries: --follower-action speed_side (app/side.py) writes "
        "an estimate of the signed error there, dead-reckoned from the last command, bounded "
        "by e_c and flipped when e_c outgrows it by 6 cm. A speed_side policy steers back "
        "from either side (tests/test_side_of_path.py): started 0.1 m left of a straight "
        "path (S1, mid height) the policy shipped on 2026-12-25 (blend recipe, four-times "
        "training set, seed 4, exported with --side-start probation) is within 15 mm from "
        "1.8 s on; 0.1 m right it first guesses the wrong side and moves away (0.144 m) "
        "before the estimate flips, and is within 15 mm from 3.0 s on (0.05 m right: "
        "0.075 m, within 15 mm from 2.4 s). Of 32 starts 3-15 cm to either side (python -m "
        "app.rl.validate POLICY --starts) it is back within 15 mm from 31 by 4.8 s; from "
        "0.15 m right with S1 at full height the robots close to 0.4997 m while it turns "
        "back, and the episode ends at 2.3 s. On a path of 0.1 m spacing a crossing can "
        "be missed, and on its arcs the estimate drifts to the outside (e_h there carries "
        "half a segment's angle, 0.05/r, towards the inside), so a payload that goes "
        "inwards is taken for outside and steered further in: the 0.1 m-spaced test route "
        "is where this policy's CTE is largest (RMSE 0.034-0.036, max 0.062-0.071 m), and "
        "an earlier policy (the heading recipe) went 0.080-0.154 m wide in 19 of 88 entries "
        "into the 0.1 m-spaced 0.8 m U-turn (python -m app.rl.validate POLICY --turns "
        "--test), where this one stays under 0.064 m in all 88 (app/side.py's known limits, "
        "policies/TRAINING_LOG.md). "
        "Second, the node's follower formula ((v_fx + v_fy) - (B + D)) / (cos d - sin d) is "
        "singular at d = yaw_e - yaw_f = 45 deg, and a left turn of radius R holds d = "
        "2 asin(0.275 / R): 40 deg at the app's 0.8 m minimum radius, where any error in the "
        "policy's v_fx + v_fy is multiplied by 7 in the follower's speed, and 45 deg at "
        "0.72 m, tighter than which the node cannot drive a left turn at all. Right turns move "
        "d away from the singularity. (The left U-turn failures by robot distance in "
        "earlier cards were not the policy: the exported speed head mapped the network's "
        "raw outputs, before the node's clip, while training mapped the clipped ones. A raw "
        "w_f of 1.3 put its excess into v_fx + v_fy, which the node then divides by "
        "cos d - sin d: the follower was sent at 5-10 m/s at d = 44 deg, and a raw v_f of "
        "0.53 on straights let the robots close up to 0.52 m. The head now clips first, "
        "and a test drives it with outputs beyond the limits.) "
        "Third, the heading in turns: the payload turns on the robots' backs only by "
        "slipping and keeps through a steady turn the yaw the entry left it. Policies that "
        "see a turn only once the payload's heading error grows turn the ego in first, and "
        "the payload stays with the follower (yaw_e - yaw_p = 0.46, yaw_p - yaw_f = 0.20 rad "
        "in a 0.8 m turn, against 0.33 each on the path): 0.10-0.13 rad behind the path "
        "for the whole turn, with proportional or integrated yaw rates alike. "
        "--balance-weight pays for keeping the payload's yaw midway between the robots' "
        "(policies/TRAINING_LOG.md)."),
}


def read_curve(run: Path) -> list[dict]:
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

    keys = (("mean_return", "mean episode return"), ("rate_success", "episodes reaching the goal"),
            ("term_track", "tracking term per step"))
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, (key, label) in zip(axes, keys, strict=True):
        for name, rows in runs.items():
            pts = [(r["env_steps"] / 1e6, r[key]) for r in rows if key in r]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1, label=name)
            if shipped and shipped[0] == name:
                hit = [r for r in rows if r["iteration"] == shipped[1]]
                if hit:
                    ax.axvline(hit[0]["env_steps"] / 1e6, color="k", ls="--", lw=0.8)
        ax.set_xlabel("PPO env steps (millions)")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("PPO from scratch on two CPU cores (dashed: the shipped checkpoint)", y=1.02)
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def read_validation(file: Path, export: str) -> dict | None:
    """The validation summary (app.rl.validate) of ``export``, with its episodes."""
    for line in file.read_text().splitlines():
        v = json.loads(line)
        if Path(v["policy"]).parent.name == export:
            out = {k: v[k] for k in v if k != "results"}
            out["per_episode"] = [
                {k: r[k] for k in ("path", "payload", "height", "cte_rmse", "he_rmse",
                                   "cte_max", "completed", "dropped", "sim_time_s")}
                for r in v["results"]]
            return out
    return None


def build_card(lay: dict, config: dict, rows: list[dict], iteration: int,
               args: argparse.Namespace, validation: dict | None, results: list) -> dict:
    from app.rl.train import git_commit

    upto = [r for r in rows if r["iteration"] <= iteration]
    last = upto[-1] if upto else {}
    card = {
        "name": f"diablo-pair PPO ({lay['name']} layout)",
        "files": {"torchscript": "policy.pt", "onnx": "policy.onnx",
                  "checkpoint": "checkpoint.pt", "curve": "training_curve.png"},
        "layout": lay,
        "reward": config["env"]["reward"],
        "reward_distance_weight": config["env"].get("distance_weight", 0.0),
        "reward_balance_weight": config["env"].get("balance_weight", 0.0),
        "reward_heading_weight": config["env"].get("heading_weight", 0.0),
        "reward_speed_cap": config["env"].get("speed_cap", SPEED_CAP),
        "reward_failure_penalty": config["env"].get("failure_penalty", FAILURE_PENALTY),
        "reward_closing_scale": config["env"].get("closing_scale", FORMATION_SCALE),
        "training_bump_share": config["env"].get("bump_fraction", 0.0),
        "training_s2_share": config["env"].get("s2_fraction"),
        "training_paths": len(config["env"].get("paths", [])),
        "action": list(ACTION_NAMES),
        "action_limits": ACTION_LIMITS.tolist(),
        "action_notes": "ego body twist (m/s, rad/s) and the follower's twist in the ego "
                        "frame; its body twist comes from layout.follower_conversion "
                        "(paper_node: the paper node's formula; adjoint: Ad(T_EF)^-1). The "
                        "caller clips to action_limits.",
        "onnx": {"input": "obs", "input_shape": [1, len(lay["inputs"])], "output": "actions",
                 "output_shape": [1, 5], "dtype": "float32"},
        "config": config,
        "training": {"method": "PPO from scratch (rsl-rl-lib PPO), no behaviour cloning",
                     "command": args.command, "iteration": iteration,
                     "env_steps": last.get("env_steps", 0),
                     "wall_clock_s": round(last.get("wall_s", 0.0), 1),
                     "run_iterations": rows[-1]["iteration"] + 1 if rows else 0,
                     "run_env_steps": rows[-1]["env_steps"] if rows else 0,
                     "run_wall_clock_s": round(rows[-1]["wall_s"], 1) if rows else 0,
                     "selection": args.selection, "machine": "2 CPU cores, no GPU"},
        "collapse_cause": COLLAPSE_NOTE,
        "known_limits": LAYOUT_LIMITS.get(lay["name"]),
        "validation": validation,
        "git_commit": git_commit(),
        "results": results,
    }
    return card


def chosen_export(run: Path, export: str) -> tuple[Path, int, Path]:
    """The folder holding the chosen policy, its iteration and its checkpoint. ``final``:
    the policy the run exported at its end (train.py), whose folder is the run itself."""
    if export == "final":
        last = json.loads((run / "summary.json").read_text())["last_iteration"]
        return run, int(last), run / "final.pt"
    iteration = int(export.split("_")[1])
    return run / export, iteration, run / f"model_{iteration}.pt"


def ship_policy_files(export: Path, checkpoint: Path, out: Path, side_start: str | None
                      ) -> dict:
    """policy.pt, policy.onnx and checkpoint.pt into ``out``; returns the layout card. With
    ``side_start`` the checkpoint is exported again with it (app.rl.policy_export) instead
    of copying the run's export."""
    out.mkdir(parents=True, exist_ok=True)
    if side_start:
        from app.rl.policy_export import export_checkpoint

        export_checkpoint(checkpoint, out, side_start)
        lay = json.loads((out / "layout.json").read_text())
        (out / "layout.json").unlink()
    else:
        for name in ("policy.pt", "policy.onnx"):
            shutil.copy(export / name, out / name)
        lay = json.loads((export / "layout.json").read_text())
    shutil.copy(checkpoint, out / "checkpoint.pt")
    return lay


#: ship's flags naming a file of app.rl.validate summaries, and the card field each fills
CARD_SETS = {"validation": "validation", "test": "test", "turns": "turn_sweep",
             "held_out": "held_out_routes"}


def card_sets(args: argparse.Namespace, export: str) -> dict:
    """The card's held-out figures, read before anything is shipped, each with the file it
    came from (which names the set, say the routes of a ``--routes-seed``): a file that is
    missing, not JSON lines or without ``export``'s summary is a ValueError naming it."""
    sets = {}
    for flag, field in CARD_SETS.items():
        if not getattr(args, flag):
            continue
        file, option = Path(getattr(args, flag)), "--" + flag.replace("_", "-")
        try:
            found = read_validation(file, export)
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ValueError(f"{option} {file}: not app.rl.validate output ({exc})") from None
        if found is None:
            raise ValueError(f"{option} {file} has no summary of {export}")
        sets[field] = {**found, "source": str(file)}
    return sets


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.rl.ship", description=__doc__)
    p.add_argument("run", help="training run folder (runs/...)")
    p.add_argument("--export", required=True,
                   help="export folder in the run (export_N), or final: its last policy")
    p.add_argument("--out", default=str(ROOT / "policies"), help="folder to ship into")
    p.add_argument("--skip-table", action="store_true")
    p.add_argument("--validation", help="JSON lines from app.rl.validate (for the card)")
    p.add_argument("--test", help="JSON lines from app.rl.validate --test: the figures of a "
                                  "set never selected on (for the card)")
    p.add_argument("--turns", help="JSON lines from app.rl.validate --turns --test: the "
                                   "turn sweep never selected on (the card's turn_sweep)")
    p.add_argument("--held-out", help="JSON lines from app.rl.validate --test --routes-seed "
                                      "K: other held-out routes (the card's held_out_routes)")
    p.add_argument("--selection", default="", help="how the checkpoint was chosen")
    p.add_argument("--command", default="", help="the training command (for the card)")
    p.add_argument("--previous", help="the run this one resumed (its curve comes first)")
    p.add_argument("--seeds", default="",
                   help="what other seeds of the same recipe gave (for the card)")
    p.add_argument("--side-start", choices=SIDE_STARTS,
                   help="a speed_side policy: export its checkpoint again with this side "
                        "start (app.rl.policy_export --side-start) instead of copying the "
                        "run's export")
    args = p.parse_args(argv)
    run, out = Path(args.run), Path(args.out)
    export, iteration, checkpoint = chosen_export(run, args.export)
    try:
        sets = card_sets(args, export.name)
        lay = ship_policy_files(export, checkpoint, out, args.side_start)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = read_curve(run)
    if args.previous:
        first = rows[0]["iteration"]
        before = [r for r in read_curve(Path(args.previous)) if r["iteration"] < first]
        offset = before[-1]["wall_s"] if before else 0.0
        rows = before + [{**r, "wall_s": r["wall_s"] + offset} for r in rows]
    plot_curve({run.name: rows}, out / "training_curve.png", (run.name, iteration))
    (out / "training_curve.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    config = json.loads((run / "config.json").read_text())
    results = []
    if not args.skip_table:
        from app.evaluate import table_main

        table_main(["--controller", "policy", "--policy", str(out / "policy.pt"),
                    "--out", str(out / "table_policy.json"), "--no-progress", "--force"])
        results = json.loads((out / "table_policy.json").read_text())["results"]
    card = build_card(lay, config, rows, iteration, args, sets.get("validation"), results)
    card.update(sets)
    if args.seeds:
        card["seeds"] = args.seeds
    (out / "policy.json").write_text(json.dumps(card, indent=1))
    print(f"shipped {export} -> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
