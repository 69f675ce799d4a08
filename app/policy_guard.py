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
from app.control.policy import first_line as _first_line
from app.limits import POLICY_MAX_BYTES
from app.safefiles import FileRefused, check_input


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
    return PolicyController.load(path)


class GuardedPolicy(Controller):
    """A policy controller whose failures during a run are one-line PolicyErrors."""

    name = "policy"

    def __init__(self, inner: PolicyController):
        self.inner = inner
        self.source = inner.source
        self.layout = inner.layout
        self.follower_conversion = inner.follower_conversion

    def reset(self) -> None:
        self.inner.reset()

    def act(self, inp: ControlInput) -> np.ndarray:
        try:
            out = self.inner.act(inp)
        except PolicyError as exc:
            raise PolicyError(f"{exc} (at t = {inp.time:.2f} s)") from None
        except Exception as exc:
            raise PolicyError(f"{self.source}: the policy failed at t = {inp.time:.2f} s "
                              f"({type(exc).__name__}: {_first_line(exc)})") from None
        out = np.asarray(out, dtype=float).reshape(-1)
        if out.shape != (5,) or not np.isfinite(out).all():
            raise PolicyError(f"{self.source}: the policy returned {out.tolist()[:6]} at "
                              f"t = {inp.time:.2f} s, expected 5 finite numbers")
        return out


__all__ = ["GuardedPolicy", "load_policy"]
