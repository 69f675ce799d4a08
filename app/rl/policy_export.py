"""Export a trained actor: TorchScript and a self-contained ONNX, with its layout card.

Both take the layout's raw inputs (the fixed normalisation is inside) and give the caller's
5 outputs; a ``--follower-action speed`` policy gets :class:`FollowerSpeedHead` as its last
step, so its outputs are the paper node's too, and a ``speed_side`` one
:class:`FollowerSideHead` (its side estimate in, and back out in v_fx - v_fy).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from rsl_rl.algorithms import PPO

from app.layouts import layout
from app.rl.model import FollowerSideHead, FollowerSpeedHead, MirrorSymmetric
from app.side import SIDE_STARTS


def export(alg: PPO, out_dir: Path, layout_name: str, follower_action: str = "relative",
           yaw_rate: str = "absolute", side_motion: str = "heading",
           side_start: str = "guess", trained_side_start: str | None = None) -> None:
    """TorchScript (policy.pt: fixed input scaling + MLP, deterministic mean) and ONNX (input
    ``obs``, 1 x N float32; output ``actions``, 1 x 5), the ONNX as one self-contained file.
    ``trained_side_start``: the side start the network trained with, when it is exported
    with another (the card then names both)."""
    import contextlib
    import io

    import onnx

    out_dir.mkdir(parents=True, exist_ok=True)
    policy = alg.get_policy()
    was_training = policy.training
    policy.eval()
    jit_model, onnx_model = policy.as_jit().to("cpu"), policy.as_onnx().to("cpu").eval()
    n = layout(layout_name).dim
    if follower_action == "speed":
        jit_model = FollowerSpeedHead(jit_model, yaw_rate)
        onnx_model = FollowerSpeedHead(onnx_model, yaw_rate)
    if follower_action == "speed_side":
        onnx_model = FollowerSideHead(onnx_model, yaw_rate, side_motion, side_start)
        jit = torch.jit.trace(FollowerSideHead(jit_model, yaw_rate, side_motion, side_start),
                              torch.zeros(2, n))
    else:
        jit = torch.jit.script(jit_model)
    jit.save(str(out_dir / "policy.pt"))
    onnx_path = out_dir / "policy.onnx"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        torch.onnx.export(onnx_model, (torch.zeros(1, n),), str(onnx_path),
                          input_names=["obs"], output_names=["actions"], opset_version=18,
                          dynamo=False)
    model = onnx.load(str(onnx_path))
    onnx.save_model(model, str(onnx_path), save_as_external_data=False)
    (out_dir / "policy.onnx.data").unlink(missing_ok=True)
    onnx.checker.check_model(str(onnx_path))
    card = {**layout(layout_name).card(), "follower_action": follower_action,
            "yaw_rate": yaw_rate,
            **({"side_motion": side_motion, "side_start": side_start}
               if follower_action == "speed_side" else {}),
            **({"side_start_trained": trained_side_start}
               if trained_side_start not in (None, side_start) else {}),
            "mirror_symmetric": isinstance(getattr(policy, "mlp", None), MirrorSymmetric)}
    (out_dir / "layout.json").write_text(json.dumps(card, indent=1))
    if was_training:
        policy.train()


def export_checkpoint(checkpoint: Path, out_dir: Path, side_start: str | None = None) -> dict:
    """Export a training checkpoint (``model_N.pt``, ``policies/checkpoint.pt``) again with
    this code's :func:`export`: the network, layout and follower action come from the config
    saved in it. Returns that config.

    ``side_start`` (a ``speed_side`` checkpoint only) exports it with another way of holding
    the side estimate's first guess than it trained with (app/side.py ``side_state``). The
    network is the same; the estimate it reads differs only while a first guess is on
    probation, which no episode that starts on the path (e_c under ``CONFIRM``) ever is."""
    from app.rl.env import VecPathEnv
    from app.rl.train import RslVecEnv, TrainConfig, build_algorithm

    try:
        saved = torch.load(str(checkpoint), weights_only=False, map_location="cpu")
    except OSError:
        raise
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        raise ValueError(f"{checkpoint}: not a training checkpoint ({type(exc).__name__})"
                         ) from None
    if not isinstance(saved, dict) or "config" not in saved:
        raise ValueError(f"{checkpoint}: not a training checkpoint (no saved config)")
    c = saved["config"]
    config = TrainConfig()
    config.env.layout = c["env"]["layout"]
    config.env.follower_action = c["env"].get("follower_action", "relative")
    config.env.yaw_rate = c["env"].get("yaw_rate", "absolute")
    config.env.side_motion = c["env"].get("side_motion", "heading")
    config.env.side_start = trained = c["env"].get("side_start", "guess")
    if side_start is not None:
        if side_start not in SIDE_STARTS:
            raise ValueError(f"side start {side_start!r}: one of {', '.join(SIDE_STARTS)}")
        if config.env.follower_action != "speed_side":
            raise ValueError(f"{checkpoint}: a side start needs a speed_side policy (this "
                             f"one's follower action is {config.env.follower_action})")
        config.env.side_start = side_start
    config.ppo.symmetric = c["ppo"].get("symmetric", False)
    for key in ("hidden_dims", "activation", "init_std", "output_bias"):
        if key in c["ppo"]:
            setattr(config.ppo, key, tuple(c["ppo"][key]) if isinstance(c["ppo"][key], list)
                    else c["ppo"][key])
    config.env.num_envs, config.env.num_workers = 1, 1  # only the shapes are needed
    env = VecPathEnv(config.env)
    try:
        alg = build_algorithm(RslVecEnv(env, config.env.time_limit), config)
        alg.load(saved, None, True)
        export(alg, out_dir, config.env.layout, config.env.follower_action,
               config.env.yaw_rate, config.env.side_motion, config.env.side_start, trained)
    finally:
        env.close()
    return c


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    p = argparse.ArgumentParser(
        prog="python -m app.rl.policy_export",
        description="export a training checkpoint again (policy.pt, policy.onnx, layout.json)")
    p.add_argument("checkpoint", help="model_N.pt of a run, or a shipped checkpoint.pt")
    p.add_argument("--out", required=True, help="folder to write the export into")
    p.add_argument("--side-start", choices=SIDE_STARTS,
                   help="a speed_side policy: hold the side estimate's first guess this way "
                        "instead of as it trained (app/side.py; the card names both)")
    args = p.parse_args(argv)
    try:
        export_checkpoint(Path(args.checkpoint), Path(args.out), args.side_start)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"exported {args.checkpoint} -> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
