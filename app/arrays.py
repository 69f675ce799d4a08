"""One code path for numpy arrays and torch tensors.

The path queries (:class:`~app.paths.track.TrackedPath`) and the task (observation, reward,
terminations: :class:`~app.task.PathTask`) are written against ``xp = namespace(x)``: numpy
itself for numpy arrays and Python numbers, so that path is numpy's own calls, unchanged;
:class:`TorchOps` for torch tensors, so the same code runs on the tensors of a GPU batch (the
Warp backend's worlds) without copying them to the host. ``TorchOps`` offers the numpy names
the task uses, with numpy's meaning where torch's differs (Python scalars in ``where``,
``minimum`` and ``clip``; ``repeat``; ``interp``; dtypes).
"""

from __future__ import annotations

from functools import cache

import numpy as np


def is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def namespace(*xs):
    """numpy, or the :class:`TorchOps` of the first torch tensor's device among ``xs``."""
    for x in xs:
        if is_torch(x):
            return _torch_ops(str(x.device))
    return np


@cache
def _torch_ops(device: str) -> TorchOps:
    return TorchOps(device)


class TorchOps:
    """The numpy functions the task uses, on torch tensors of one device (float64 unless an
    input says otherwise); names torch shares with numpy pass through."""

    def __init__(self, device: str):
        import torch

        self.torch, self.device = torch, torch.device(device)
        self.float64, self.int64, self.bool_ = torch.float64, torch.int64, torch.bool

    def __getattr__(self, name: str):  # hypot, arctan2, cos, exp, concatenate, stack, ...
        return getattr(self.torch, name)

    def _dtype(self, dtype):
        """A torch dtype for the Python types the task passes (float, int, bool)."""
        return {float: self.float64, int: self.int64, bool: self.bool_}.get(dtype, dtype)

    def asarray(self, x, dtype=None):
        if not is_torch(x) and dtype is None:
            dtype = self.float64 if np.asarray(x).dtype.kind == "f" else None
        return self.torch.as_tensor(x, dtype=self._dtype(dtype), device=self.device)

    def _t(self, x, like):
        return x if is_torch(x) else self.torch.as_tensor(x, dtype=like.dtype,
                                                          device=self.device)

    def where(self, cond, a, b):
        like = a if is_torch(a) else b if is_torch(b) else self.zeros(0)
        return self.torch.where(cond, self._t(a, like), self._t(b, like))

    def minimum(self, a, b):
        like = a if is_torch(a) else b
        return self.torch.minimum(self._t(a, like), self._t(b, like))

    def maximum(self, a, b):
        like = a if is_torch(a) else b
        return self.torch.maximum(self._t(a, like), self._t(b, like))

    def clip(self, x, lo, hi):
        x = self.asarray(x)
        return self.maximum(self.minimum(x, hi), lo)

    def zeros(self, shape, dtype=float):
        return self.torch.zeros(shape, dtype=self._dtype(dtype), device=self.device)

    def empty(self, shape, dtype=float):
        return self.torch.empty(shape, dtype=self._dtype(dtype), device=self.device)

    def flatnonzero(self, x):
        return self.torch.nonzero(x.reshape(-1)).reshape(-1)

    def arange(self, *args):
        return self.torch.arange(*args, device=self.device)

    def copy(self, x):
        return x.clone()

    def repeat(self, x, n: int):
        return self.torch.repeat_interleave(x, n)

    def broadcast_to(self, x, shape):
        return self.torch.broadcast_to(self.asarray(x), shape)

    def interp(self, x, xp, fp):
        """numpy's ``interp`` (``xp`` non-decreasing; clamped at both ends)."""
        x = self.asarray(x)
        i = self.torch.searchsorted(xp, x, right=True).clamp(1, len(xp) - 1)
        x0, x1, f0, f1 = xp[i - 1], xp[i], fp[i - 1], fp[i]
        span = x1 - x0
        t = self.torch.where(span > 0, (x - x0) / self.torch.where(span > 0, span, 1.0), 0.0)
        out = f0 + t.clamp(0.0, 1.0) * (f1 - f0)
        out = self.torch.where(x <= xp[0], fp[0], out)
        return self.torch.where(x >= xp[-1], fp[-1], out)
