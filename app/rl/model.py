"""The actor and critic: rsl-rl's MLPModel with a fixed input normalisation.

rsl-rl's own normaliser keeps running statistics that never stop moving; here the inputs
are scaled by the layout's fixed ``(x - offset) / scale`` (app/layouts.py), which is exported
with the network, so the ONNX takes the paper node's raw inputs. The per-action initial
std and the initial output (both robots driving forward: the follower's "relative" twist is
its own twist in the ego frame, so zero would stand it still) are set through the model's
own parameters, with the policy head's weights scaled by 0.01 so the first actions are that
bias plus exploration noise, not a random network's output.
"""

from __future__ import annotations

import torch
from rsl_rl.models import MLPModel
from torch import nn

from app.side import side_state, split
from app.task import ACTION_LIMITS


class FixedScaling(nn.Module):
    """``(x - offset) / scale`` with constant buffers (saved, exported, never updated)."""

    def __init__(self, offset, scale) -> None:
        super().__init__()
        self.register_buffer("offset", torch.as_tensor(offset, dtype=torch.float32))
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.offset) / self.scale


class MirrorSymmetric(nn.Module):
    """An MLP made left-right symmetric by construction: ``(f(x) + S_a f(S_o x)) / 2``.

    ``S_o`` and ``S_a`` are the signs of the inputs and outputs under the mirror of the world
    (app.layouts.mirror); the fixed normalisation has zero offset on every odd input, so the
    normalised inputs mirror with the same signs. A left turn is then answered exactly as
    the mirrored right turn: the policy cannot learn one side better than the other.
    ``keep`` zeroes the inputs the actor must not read."""

    def __init__(self, mlp: nn.Module, obs_sign, obs_keep, act_sign) -> None:
        super().__init__()
        self.mlp = mlp
        self.register_buffer("obs_sign", torch.as_tensor(obs_sign, dtype=torch.float32))
        self.register_buffer("obs_keep", torch.as_tensor(obs_keep, dtype=torch.float32))
        self.register_buffer("act_sign", torch.as_tensor(act_sign, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x * self.obs_keep
        return 0.5 * (self.mlp(x) + self.act_sign * self.mlp(x * self.obs_sign))


class ScaledMLPModel(MLPModel):
    def __init__(self, obs, obs_groups, obs_set, output_dim, *, input_offset, input_scale,
                 init_std_per_output=None, output_bias=None, mirror=None, **kwargs) -> None:
        kwargs["obs_normalization"] = False
        super().__init__(obs, obs_groups, obs_set, output_dim, **kwargs)
        if len(input_offset) != self.obs_dim or len(input_scale) != self.obs_dim:
            raise ValueError(f"{obs_set}: normalisation has {len(input_offset)} entries for "
                             f"{self.obs_dim} inputs")
        self.obs_normalizer = FixedScaling(input_offset, input_scale)
        with torch.no_grad():
            last = [m for m in self.mlp.modules() if isinstance(m, nn.Linear)][-1]
            if output_bias is not None:  # a policy head that starts near the bias
                last.weight.mul_(0.01)
                last.bias[: len(output_bias)] = torch.as_tensor(output_bias)
            if init_std_per_output is not None and self.distribution is not None:
                self.distribution.std_param.copy_(torch.as_tensor(init_std_per_output))
        if mirror is not None:
            if self.distribution is not None and self.distribution.input_dim != output_dim:
                raise ValueError("a mirror-symmetric actor needs a state-independent std")
            self.mlp = MirrorSymmetric(self.mlp, mirror["obs_sign"], mirror["obs_keep"],
                                       mirror["act_sign"])

    def update_normalization(self, obs) -> None:
        """Fixed normalisation: nothing to learn."""


class FollowerSpeedHead(nn.Module):
    """The last step of an exported ``--follower-action speed`` policy: its (v_e, w_e, v_f,
    unused, w_f) mapped to the paper node's outputs, as
    :func:`app.task.node_action_from_follower_speed` does (a test checks they agree), so the
    ONNX still takes the node's 17 inputs and gives the node's 5 outputs."""

    def __init__(self, policy: nn.Module, yaw_rate: str = "absolute") -> None:
        super().__init__()
        self.policy = policy
        self.register_buffer("limits", torch.as_tensor(ACTION_LIMITS, dtype=torch.float32))
        # --yaw-rate delta: the previous w_e and w_f (inputs 4 and 7) added to the network's
        # (app.task.yaw_rates_from_delta); zero gains for "absolute".
        gain = [0.0, 1.0, 0.0, 0.0, 1.0] if yaw_rate == "delta" else [0.0] * 5
        self.register_buffer("previous_gain", torch.as_tensor(gain, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        a = self._clipped(self.policy(obs), obs)
        half = self._half(a, obs)
        return torch.stack([a[:, 0], a[:, 1], half, half, a[:, 4]], dim=1)

    def _clipped(self, raw: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        # Clipped first, as training clips before the map: the node clips w_f to +/-1 after,
        # and a raw w_f beyond it here would put its excess into v_fx + v_fy, which the node
        # divides by cos d - sin d (near zero in a left turn): metres per second of error.
        # obs[:, 3:8] is task.PREV_ACTION (TorchScript takes no slice constant)
        raw = raw + self.previous_gain.to(raw.dtype) * obs[:, 3:8]
        lim = self.limits.to(raw.dtype)
        return torch.maximum(torch.minimum(raw, lim), -lim)

    def _half(self, a: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        d = obs[:, 14]
        return 0.5 * (a[:, 2] * (torch.cos(d) - torch.sin(d)) + a[:, 4] * (obs[:, 16] - obs[:, 15]))


class FollowerSideHead(FollowerSpeedHead):
    """A ``speed_side`` policy's: the side estimate (app/side.py) computed from the node's 17
    inputs and given to the network as its 18th, and written back into v_fx - v_fy, as
    :func:`app.task.node_action_from_follower_speed` does with ``side``. Traced, not
    scripted, for TorchScript (app/side.py serves numpy and torch alike)."""

    def __init__(self, policy: torch.nn.Module, yaw_rate: str = "absolute",
                 side_motion: str = "heading", side_start: str = "guess") -> None:
        super().__init__(policy, yaw_rate)
        self.side_motion, self.side_start = side_motion, side_start

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        estimate, memory = side_state(obs, self.side_motion, self.side_start)
        a = self._clipped(self.policy(torch.cat([obs, estimate[:, None]], dim=1)), obs)
        v_fx, v_fy = split(self._half(a, obs), memory, float(ACTION_LIMITS[2]))
        return torch.stack([a[:, 0], a[:, 1], v_fx, v_fy, a[:, 4]], dim=1)
