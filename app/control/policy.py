"""The trained PPO policy as a controller: a TorchScript file (observation normaliser and
MLP, deterministic mean action), fed the 17-vector observation of :mod:`app.task`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.control.base import ControlInput, Controller
from app.task import ACTION_LIMITS, OBS_DIM


class PolicyError(ValueError):
    """A missing or unusable policy file (one line, names the file)."""


class PolicyController(Controller):
    name = "policy"

    def __init__(self, module, source: str):
        import torch

        self._torch = torch
        self.module = module
        self.source = source
        torch.set_num_threads(1)

    @classmethod
    def load(cls, file: str | Path) -> PolicyController:
        path = Path(file)
        if not path.is_file():
            raise PolicyError(f"{path}: no policy file (train one with `python -m app train`)")
        try:
            import torch

            module = torch.jit.load(str(path), map_location="cpu")
            module.eval()
            with torch.inference_mode():
                out = module(torch.zeros(1, OBS_DIM))
        except Exception as exc:  # torch raises many kinds on a bad file
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise PolicyError(f"{path}: not a usable TorchScript policy ({first[:120]})") from None
        if tuple(out.shape) != (1, 5):
            raise PolicyError(f"{path}: policy returns shape {tuple(out.shape)}, expected (1, 5)")
        return cls(module, str(path))

    def act(self, inp: ControlInput) -> np.ndarray:
        torch = self._torch
        with torch.inference_mode():
            out = self.module(torch.as_tensor(inp.obs, dtype=torch.float32).reshape(1, OBS_DIM))
        return np.clip(out.numpy().reshape(5).astype(float), -ACTION_LIMITS, ACTION_LIMITS)

