"""Export a trained actor: TorchScript and a self-contained ONNX, with its layout card.

Both take the layout's raw inputs (the fixed normalisation is inside) and give the caller's
5 outputs; a ``--follower-action speed`` policy gets :class:`FollowerSpeedHead` as its last
step, so its outputs are the paper node's too.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from rsl_rl.algorithms import PPO

from app.layouts import layout
from app.rl.model import FollowerSpeedHead, MirrorSymmetric


def export(alg: PPO, out_dir: Path, layout_name: str, follower_action: str = "relative"
           ) -> None:
    """TorchScript (policy.pt: fixed input scaling + MLP, deterministic mean) and ONNX (input
    ``obs``, 1 x N float32; output ``actions``, 1 x 5), the ONNX as one self-contained file."""
    import contextlib
    import io

    import onnx

    out_dir.mkdir(parents=True, exist_ok=True)
    policy = alg.get_policy()
    was_training = policy.training
    policy.eval()
    jit_model, onnx_model = policy.as_jit().to("cpu"), policy.as_onnx().to("cpu").eval()
    if follower_action == "speed":
        jit_model, onnx_model = FollowerSpeedHead(jit_model), FollowerSpeedHead(onnx_model)
    torch.jit.script(jit_model).save(str(out_dir / "policy.pt"))
    onnx_path = out_dir / "policy.onnx"
    n = layout(layout_name).dim
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        torch.onnx.export(onnx_model, (torch.zeros(1, n),), str(onnx_path),
                          input_names=["obs"], output_names=["actions"], opset_version=18,
                          dynamo=False)
    model = onnx.load(str(onnx_path))
    onnx.save_model(model, str(onnx_path), save_as_external_data=False)
    (out_dir / "policy.onnx.data").unlink(missing_ok=True)
    onnx.checker.check_model(str(onnx_path))
    card = {**layout(layout_name).card(), "follower_action": follower_action,
            "mirror_symmetric": isinstance(getattr(policy, "mlp", None), MirrorSymmetric)}
    (out_dir / "layout.json").write_text(json.dumps(card, indent=1))
    if was_training:
        policy.train()
