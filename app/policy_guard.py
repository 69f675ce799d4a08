"""Policy files that load but behave badly: one line naming the file and what is wrong.

:func:`load_policy` reads a TorchScript policy for the command line: the file must be a
regular file within :data:`~app.limits.POLICY_MAX_BYTES` (a FIFO would hang
``torch.jit.load``), and a probe call on a zero observation must return one tensor of 5
numbers (not a tuple, a dict or another shape). :class:`GuardedPolicy` wraps the loaded
controller so a policy that raises, or returns something else or non-finite numbers later
in the run, stops the run with a :class:`~app.control.policy.PolicyError` that names the
file, instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.control.base import ControlInput, Controller
from app.control.policy import PolicyController, PolicyError
from app.limits import POLICY_MAX_BYTES
from app.safefiles import FileRefused, check_input
from app.task import OBS_DIM


def _first_line(exc: BaseException) -> str:
    """The line of an exception that says what went wrong (TorchScript puts a traceback of
    the scripted code first and the error itself last)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    line = lines[-1] if "TorchScript interpreter" in lines[0] else lines[0]
    return line[:160]


def _describe(out) -> str:
    if isinstance(out, tuple | list):
        return f"a {type(out).__name__} of {len(out)} values"
    if isinstance(out, dict):
        return f"a dict (keys {', '.join(map(str, list(out)[:4]))})"
    shape = getattr(out, "shape", None)
    return f"shape {tuple(shape)}" if shape is not None else f"a {type(out).__name__}"


def load_policy(file: str | Path) -> PolicyController:
    """Load and probe a TorchScript policy; every problem is one :class:`PolicyError`."""
    path = Path(file)
    try:
        check_input(path, POLICY_MAX_BYTES, "--policy")
    except FileRefused as exc:
        if not path.exists():
            raise PolicyError(f"{path}: no policy file (train one with `python -m app train`)"
                              ) from None
        raise PolicyError(str(exc)) from None
    try:
        import torch

        module = torch.jit.load(str(path), map_location="cpu")
        module.eval()
        with torch.inference_mode():
            out = module(torch.zeros(1, OBS_DIM))
    except Exception as exc:  # torch raises many kinds on a bad file
        raise PolicyError(f"{path}: not a usable TorchScript policy ({_first_line(exc)})"
                          ) from None
    if not isinstance(out, torch.Tensor) or tuple(out.shape) != (1, 5):
        raise PolicyError(f"{path}: the policy returns {_describe(out)}, expected one tensor "
                          f"of shape (1, 5)")
    return PolicyController(module, str(path))


class GuardedPolicy(Controller):
    """A policy controller whose failures during a run are one-line PolicyErrors."""

    name = "policy"

    def __init__(self, inner: PolicyController):
        self.inner = inner
        self.source = inner.source

    def reset(self) -> None:
        self.inner.reset()

    def act(self, inp: ControlInput) -> np.ndarray:
        try:
            out = self.inner.act(inp)
        except Exception as exc:
            raise PolicyError(f"{self.source}: the policy failed at t = {inp.time:.2f} s "
                              f"({type(exc).__name__}: {_first_line(exc)})") from None
        out = np.asarray(out, dtype=float).reshape(-1)
        if out.shape != (5,) or not np.isfinite(out).all():
            raise PolicyError(f"{self.source}: the policy returned {out.tolist()[:6]} at "
                              f"t = {inp.time:.2f} s, expected 5 finite numbers")
        return out


__all__ = ["GuardedPolicy", "load_policy"]
