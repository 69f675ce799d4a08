"""What a :class:`~app.sim.world.World` reset needs: :class:`SimConfig` and its checks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.limits import LIMITS
from app.model import dimensions as D
from app.model import scene
from app.model.scene import PayloadSpec
from app.sim.lowlevel import validate_leg_length


def _float_list(value, n: int, name: str) -> list[float]:
    """``n`` finite floats from a sequence or array, or a ValueError naming ``name``."""
    try:
        out = [float(v) for v in (value.ravel().tolist() if isinstance(value, np.ndarray)
                                  else value)]
    except (TypeError, ValueError):
        out = []
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: need {n} finite numbers, got {value!r}")
    return out


def _check_friction(value: float, name: str) -> float:
    lo, hi = LIMITS[name].physical
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name}: friction must be in {lo:g}..{hi:g}, got {value!r}")
    return float(value)


def resolve_height(value: float | str, name: str = "height") -> float:
    if isinstance(value, str):
        try:
            return D.LEG_HEIGHTS[value]
        except KeyError:
            raise ValueError(f"{name}: expected 'max', 'mid' or metres, got {value!r}") from None
    return validate_leg_length(value, name)


@dataclass(frozen=True)
class SimConfig:
    """Everything a reset needs. Start offsets are in the start frame (x along the path)."""

    payload: str = "S1"
    payload_size: tuple[float, float, float] | None = None  # overrides the named payload
    payload_mass: float | None = None
    payload_friction: float = scene.PAYLOAD_FRICTION
    ground_friction: float = scene.GROUND_FRICTION
    height: float | str = "max"
    follower_height: float | str | None = None  # None: same as the ego
    spacing: float = 0.55
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # payload centre x, y, yaw
    ego_offset: tuple[float, float] = (0.0, 0.0)
    follower_offset: tuple[float, float] = (0.0, 0.0)
    actuator_delay: float = 0.0  # s, 0..0.02
    roll_levelling: bool = True
    dynamics: str = "paper"
    seed: int = 0

    def payload_spec(self) -> PayloadSpec:
        base = scene.payload_spec(self.payload)
        size = tuple(self.payload_size) if self.payload_size is not None else base.size
        mass = self.payload_mass if self.payload_mass is not None else base.mass
        name = base.name if (size, mass) == (base.size, base.mass) else "custom"
        return PayloadSpec(size=size, mass=mass, name=name)

    def validate(self) -> SimConfig:
        self.payload_spec()
        _check_friction(self.payload_friction, "payload_friction")
        _check_friction(self.ground_friction, "ground_friction")
        resolve_height(self.height, "height")
        if self.follower_height is not None:
            resolve_height(self.follower_height, "follower_height")
        if not (math.isfinite(self.spacing) and 0.5 < self.spacing < 1.75):
            raise ValueError(f"spacing: must be in (0.5, 1.75) m, got {self.spacing!r}")
        for name in ("start", "ego_offset", "follower_offset"):
            if not all(math.isfinite(v) for v in getattr(self, name)):
                raise ValueError(f"{name}: must be finite numbers, got {getattr(self, name)}")
        if not (math.isfinite(self.actuator_delay) and 0.0 <= self.actuator_delay <= 0.02):
            raise ValueError(f"actuator_delay: must be in 0..0.02 s, got {self.actuator_delay!r}")
        if self.dynamics != "paper":
            raise ValueError(f"dynamics: only 'paper' (pitch locked) is modelled, "
                             f"got {self.dynamics!r}")
        return self
