"""The trained PPO policy as a controller: a TorchScript file (fixed input scaling and MLP,
deterministic mean action), fed the inputs of its observation layout (app/layouts.py).

The layout comes from the policy's card: ``policy.json`` beside the file (key ``layout``),
or ``layout.json`` (what ``train`` writes into a run folder); a file without either is
matched to a layout by its input count. The layout also says how the follower's part of
the command is converted (the paper node's formula, or the adjoint).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app.control.base import ControlInput, Controller
from app.layouts import ObsLayout, layout, layout_for_inputs
from app.task import OBS_DIM, sanitize_action


class PolicyError(ValueError):
    """A missing or unusable policy file (one line, names the file)."""


def first_line(exc: BaseException) -> str:
    """The line of an exception that says what went wrong (TorchScript puts a traceback of
    the scripted code first and the error itself last)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    line = lines[-1] if "TorchScript interpreter" in lines[0] or "Traceback" in lines[0] \
        else lines[0]
    return line[:160]


def card_layout(policy_file: Path) -> ObsLayout | None:
    """The layout named by the card beside ``policy_file``, if there is one."""
    for name, key in (("policy.json", "layout"), ("layout.json", None)):
        card = policy_file.parent / name
        if not card.is_file():
            continue
        try:
            data = json.loads(card.read_text())
            entry = data[key] if key else data
            return layout(entry["name"] if isinstance(entry, dict) else entry)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise PolicyError(f"{card}: not a usable policy card ({exc})") from None
    return None


class PolicyController(Controller):
    name = "policy"

    def __init__(self, module, source: str, obs_layout: ObsLayout):
        import torch

        self._torch = torch
        self.module = module
        self.source = source
        self.layout = obs_layout
        self.follower_conversion = obs_layout.follower_conversion
        torch.set_num_threads(1)

    @classmethod
    def load(cls, file: str | Path) -> PolicyController:
        path = Path(file)
        if not path.is_file():
            raise PolicyError(f"{path}: no policy file (train one with `python -m app train`)")
        lay = card_layout(path)
        try:
            import torch

            module = torch.jit.load(str(path), map_location="cpu")
            module.eval()
        except Exception as exc:  # torch raises many kinds on a bad file
            raise PolicyError(f"{path}: not a usable TorchScript policy ({first_line(exc)})"
                              ) from None
        if lay is None:
            n = _input_count(module, torch)
            lay = layout_for_inputs(n) if n else None
            if lay is None:
                raise PolicyError(f"{path}: no card and no known input count")
        ctrl = cls(module, str(path), lay)
        out = ctrl._forward(np.zeros(lay.dim))
        if out.shape != (5,):
            raise PolicyError(f"{path}: policy returns {out.size} values, expected 5")
        return ctrl

    def _forward(self, x: np.ndarray) -> np.ndarray:
        torch = self._torch
        try:
            with torch.inference_mode():
                out = self.module(torch.as_tensor(x, dtype=torch.float32).reshape(1, -1))
        except Exception as exc:
            raise PolicyError(f"{self.source}: the policy failed on a {self.layout.dim}-input "
                              f"observation ({first_line(exc)})") from None
        if not isinstance(out, torch.Tensor):
            kind = type(out).__name__
            raise PolicyError(f"{self.source}: the policy returns a {kind}, expected one "
                              f"tensor of 5 values")
        return out.numpy().reshape(-1).astype(float)

    def act(self, inp: ControlInput) -> np.ndarray:
        extra = inp.extra if inp.extra is not None else np.zeros(9)
        out = self._forward(self.layout.assemble(inp.obs, extra))
        if out.shape != (5,) or not np.isfinite(out).all():
            raise PolicyError(f"{self.source}: the policy returned {out.tolist()[:6]}, "
                              f"expected 5 finite numbers")
        return sanitize_action(out)


def _input_count(module, torch) -> int | None:
    """The input size of a policy without a card: try each layout's."""
    from app.layouts import LAYOUTS

    for lay in LAYOUTS.values():
        try:
            with torch.inference_mode():
                module(torch.zeros(1, lay.dim))
            return lay.dim
        except Exception:  # noqa: BLE001 - a shape mismatch, try the next size
            continue
    return None


def load_policy(file: str | Path, warm_calls: int = 0
                ) -> tuple[PolicyController | None, str | None]:
    """``(controller, None)``, or ``(None, reason)`` with a one-line reason whatever went
    wrong (a bad file, torch missing or broken). ``warm_calls`` runs the policy that many
    times on a zero input: TorchScript optimises on the first calls (tens of ms), better
    done here than in a real-time loop's first control periods."""
    try:
        ctrl = PolicyController.load(file)
        warm = ControlInput(0.0, np.zeros((3, 3)), np.zeros(OBS_DIM), None)
        for _ in range(warm_calls):
            ctrl.act(warm)
    except PolicyError as exc:
        return None, str(exc)
    except Exception as exc:  # noqa: BLE001 - torch missing or broken: still one line
        return None, f"{file}: cannot load the policy ({exc})"
    return ctrl, None
