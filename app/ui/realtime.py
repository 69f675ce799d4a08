"""The measured real-time factor: simulated time advanced per second of the runner's clock.

The runner reports every control period it finishes (:meth:`RealTimeMeter.add`: when, and
how much simulated time it advanced); :meth:`RealTimeMeter.factor` is the simulated time
over the clock time spanned by the last :data:`WINDOW` seconds of those reports. A stall
(no period finished for a while) counts up to the moment asked, so a frozen physics thread
reads as falling behind instead of keeping its last good figure. Pauses and speed changes
start the window afresh (:meth:`RealTimeMeter.restart`): a paused run is not behind.

The clock is the runner's (tests hand in a fake one), so the figure and its text are
testable without wall-clock timing.
"""

from __future__ import annotations

import threading
from collections import deque

WINDOW = 5.0  # s of clock time the factor averages over
MIN_SPAN = 1.0  # s of clock time before there is a figure at all
STALL_GAP = 0.1  # s without a finished period before the gap counts as time lost
BEHIND = 0.03  # a factor this far (relative) under the asked speed is "behind"


class RealTimeMeter:
    """Sliding-window simulated-time / clock-time ratio (thread-safe: the physics thread
    adds, the UI thread reads)."""

    def __init__(self, window: float = WINDOW):
        self.window = window
        self._lock = threading.Lock()
        self._marks: deque[tuple[float, float]] = deque()  # (clock time, sim time so far)
        self._sim = 0.0

    def restart(self) -> None:
        with self._lock:
            self._marks.clear()
            self._sim = 0.0

    def add(self, now: float, sim_dt: float) -> None:
        """A control period finished at clock time ``now``, advancing ``sim_dt`` s."""
        with self._lock:
            self._sim += sim_dt
            marks = self._marks
            marks.append((now, self._sim))
            while len(marks) > 2 and marks[1][0] <= now - self.window:
                marks.popleft()

    def factor(self, now: float | None = None) -> float | None:
        """Simulated seconds per clock second over the window (None: under
        :data:`MIN_SPAN` of data). ``now`` (the clock) makes a stall count."""
        with self._lock:
            if len(self._marks) < 2:
                return None
            (t0, s0), (t1, s1) = self._marks[0], self._marks[-1]
        end = t1 if now is None or now - t1 < STALL_GAP else now
        span = end - t0
        if span < MIN_SPAN:
            return None
        return (s1 - s0) / span


def rtf_text(factor: float | None, speed: float) -> str:
    """The panel's read-out: "1.00x real time", or "0.85x — behind real time" (at 1x), or
    "1.70x — behind the 2x asked"; empty while there is no figure."""
    if factor is None:
        return ""
    if factor >= speed * (1.0 - BEHIND):
        return f"{factor:.2f}x real time"
    target = "real time" if speed == 1.0 else f"the {speed:g}x asked"
    return f"{factor:.2f}x — behind {target}"


__all__ = ["RealTimeMeter", "rtf_text", "WINDOW", "BEHIND"]
