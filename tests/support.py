"""Helpers the tests share: waiting on a condition, and a clock that moves only when told.

Tests assert on simulated time and on counts, never on wall-clock speed: code that paces
itself (the physics runner, the teleop timeout, the ROS bridge's loops and watchdogs) takes
a clock, and the tests hand it a :class:`FakeClock`. Wall-clock timeouts here only bound how
long a test waits for something that should happen; they are not what a test checks.
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from typing import Any


def wait_for(cond: Callable[[], Any], timeout: float = 60.0, what: str = "condition",
             poll: float = 0.02) -> Any:
    """Poll ``cond`` until it returns something true and return that; fail after
    ``timeout`` wall-clock seconds (a hang guard, generous for a busy machine)."""
    t0 = time.monotonic()
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


def wait_for_gui(client, app, what: str = "its GUI") -> None:
    """Wait until a ProbeClient has the whole panel: a GUI arrives as many messages, and the
    Disturb tab's last form (and, with a sessions folder, the Sessions tab) is built last."""
    wait_for(lambda: client.has("Apply payload") and (app.sessions_dir is None
                                                       or client.has("Session")),
             what=f"{what} (up to its last tab)")


class FakeClock:
    """A monotonic clock that moves only when told: :meth:`advance` (the test) or
    :meth:`sleep` (the code under test, which then never really sleeps). Call it like
    ``time.monotonic``; ``t`` is the current time. ``on_advance(fn)`` calls ``fn(old, new)``
    each time it moves (for inputs that arrive over time, such as mocap poses)."""

    def __init__(self, t: float = 1000.0):
        self.t = float(t)
        self._hooks: list[Callable[[float, float], None]] = []

    def __call__(self) -> float:
        return self.t

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        assert math.isfinite(dt) and dt >= 0.0, dt
        old = self.t
        self.t = old + dt
        for hook in self._hooks:
            hook(old, self.t)

    def sleep(self, dt: float) -> None:
        self.advance(max(0.0, float(dt)))

    def on_advance(self, fn: Callable[[float, float], None]) -> None:
        self._hooks.append(fn)


def caught_up(runner) -> bool:
    """The runner has stepped every control period due by its clock (or is paused)."""
    due = runner.next_period_at
    return due is None or due > runner.clock()


def advance_runner(runner, clock: FakeClock, seconds: float, chunk: float = 0.1) -> None:
    """Move the runner's clock on by ``seconds`` in chunks (under the runner's 0.25 s stall
    limit), waiting after each chunk until the runner has stepped every period now due."""
    left = seconds
    while left > 1e-12:
        dt = min(chunk, left)
        clock.advance(dt)
        left -= dt
        wait_for(lambda: caught_up(runner), what="the runner to catch up with its clock")


def run_until(runner, clock: FakeClock, cond: Callable[[], Any], limit: float,
              what: str = "condition", chunk: float = 0.05) -> float:
    """Advance the runner's clock ``chunk`` at a time until ``cond()`` holds; fail once
    ``limit`` seconds of clock time have passed. Returns the clock time it took."""
    t0 = clock.t
    while not cond():
        if clock.t - t0 > limit:
            raise AssertionError(f"{what}: not within {limit} s of the runner's clock")
        advance_runner(runner, clock, chunk, chunk)
    return clock.t - t0


def default_sigint() -> None:
    """``preexec_fn`` for a child the test will Ctrl-C: SIGINT back to its default.

    A shell's background job (``make test &``) starts with SIGINT ignored, every child
    inherits that, and a Python started with SIGINT ignored never raises KeyboardInterrupt:
    a test of Ctrl-C handling would then test how the suite was launched."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
