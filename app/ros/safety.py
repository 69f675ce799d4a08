"""Safety for every drive mode: command limits and watchdogs (plain Python, no ROS).

- :class:`TwistLimits` clamps a body twist to the real robots' limits (forward +/-1.0 m/s,
  yaw +/-5 rad/s by default, tighter if asked) and turns NaN or inf into a stop.
- :class:`Watchdog` tracks when each named input (a mocap pose, a command topic) last
  arrived; :meth:`Watchdog.stale` lists those older than the timeout (0.2 s) or never seen.
  The loops publish zero commands while anything they need is stale.
- :class:`Clock` is what the loops pace themselves and their watchdogs by: the monotonic
  clock and ``time.sleep`` unless a test hands in a clock it controls.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from app.model import dimensions as D

WATCHDOG_TIMEOUT = 0.2


@dataclass(frozen=True)
class Clock:
    """``now()`` in seconds (monotonic) and ``sleep(seconds)``; both in the same time."""

    now: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep


MONOTONIC = Clock()


@dataclass(frozen=True)
class TwistLimits:
    max_forward: float = D.MAX_FORWARD  # m/s
    max_yaw: float = D.MAX_YAW_RATE  # rad/s

    def __post_init__(self) -> None:
        for name in ("max_forward", "max_yaw"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be a non-negative number, got {v!r}")
        if self.max_forward > D.MAX_FORWARD or self.max_yaw > D.MAX_YAW_RATE:
            raise ValueError(f"limits: the robots allow at most {D.MAX_FORWARD} m/s and "
                             f"{D.MAX_YAW_RATE} rad/s")

    def clamp(self, v: float, w: float) -> tuple[float, float]:
        """The twist within the limits; any non-finite value stops the robot."""
        try:
            v, w = float(v), float(w)
        except (TypeError, ValueError):
            return 0.0, 0.0
        if not (math.isfinite(v) and math.isfinite(w)):
            return 0.0, 0.0
        return (max(-self.max_forward, min(self.max_forward, v)),
                max(-self.max_yaw, min(self.max_yaw, w)))


class Watchdog:
    """When each input last arrived (monotonic clock); thread-safe enough for callbacks."""

    def __init__(self, names, timeout: float = WATCHDOG_TIMEOUT,
                 clock: Callable[[], float] = time.monotonic):
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"watchdog: timeout must be positive, got {timeout!r}")
        self.timeout = float(timeout)
        self.clock = clock
        self._last: dict[str, float | None] = {n: None for n in names}
        self._lock = threading.Lock()

    @property
    def names(self) -> list[str]:
        return list(self._last)

    def feed(self, name: str, now: float | None = None) -> None:
        with self._lock:
            self._last[name] = self.clock() if now is None else now

    def age(self, name: str, now: float | None = None) -> float:
        last = self._last.get(name)
        if last is None:
            return math.inf
        return (self.clock() if now is None else now) - last

    def stale(self, now: float | None = None) -> list[str]:
        now = self.clock() if now is None else now
        return [n for n in self._last if self.age(n, now) > self.timeout]

    def ok(self, now: float | None = None) -> bool:
        return not self.stale(now)

    def seen_all(self) -> bool:
        return all(v is not None for v in self._last.values())
