"""The browser's recent history: the plots' last 60 s and the payload's trail.

:class:`RecentHistory` is an episode listener, like the session recorder: it gets every
step (on the physics thread) and starts afresh on a reset or a new path. The UI thread reads
copies through :meth:`rows` (every plotted quantity, :data:`COLUMNS`), :meth:`errors` and
:meth:`trail`. Each quantity comes from where the simulation produces it: the errors from
the task's step result, the twists from the world's step info, the robot distance from the
observation, the payload's place on the bars from the world state
(:func:`~app.sim.state.payload_on_bars`). A replay builds the same rows from a recording
(:func:`app.ui.replay_view.replay_rows`).
"""

from __future__ import annotations

import math
import threading

import numpy as np

from app.sim.world import CONTROL_DT

HISTORY_SECONDS = 60.0
TRAIL_SPACING = 0.02  # m between trail points
TRAIL_POINTS = 3000
# The columns of :meth:`RecentHistory.rows`: errors (paper, geometric), the commanded and
# executed (v, w) of both robots, the robot distance and the payload on the bars.
COLUMNS = ("t", "paper_cte", "paper_he", "geo_cte", "geo_he",
           "cmd_ego_v", "cmd_ego_w", "cmd_follower_v", "cmd_follower_w",
           "exec_ego_v", "exec_ego_w", "exec_follower_v", "exec_follower_w",
           "distance", "slip_along", "slip_across")
COL = {name: i for i, name in enumerate(COLUMNS)}


class Ring:
    """A fixed-size ring buffer of float rows."""

    def __init__(self, size: int, columns: int):
        self.data = np.zeros((size, columns))
        self.n = 0
        self.i = 0

    def clear(self) -> None:
        self.n = self.i = 0

    def add(self, row) -> None:
        self.data[self.i] = row
        self.i = (self.i + 1) % len(self.data)
        self.n = min(self.n + 1, len(self.data))

    def last(self) -> np.ndarray | None:
        return self.data[(self.i - 1) % len(self.data)] if self.n else None

    def ordered(self) -> np.ndarray:
        if self.n < len(self.data):
            return self.data[:self.n].copy()
        return np.concatenate([self.data[self.i:], self.data[:self.i]])


class RecentHistory:
    """Errors per step (t, paper CTE, paper HE, geometric CTE, geometric HE) and the
    payload's positions, 2 cm apart."""

    def __init__(self):
        self._lock = threading.Lock()
        self._errors = Ring(int(HISTORY_SECONDS / CONTROL_DT), len(COLUMNS))
        self._trail = Ring(TRAIL_POINTS, 2)

    def attach(self, episode) -> RecentHistory:
        episode.add_listener(self)
        self._restart(episode)
        return self

    # ------------------------------------------------------------ episode listener API
    def on_step(self, episode, step) -> None:
        r, i = step.result, step.info
        s = episode.world.state()
        slip = s.payload_slip
        with self._lock:
            self._errors.add((s.time, r.paper_cte[0], r.paper_he[0], r.geo_cte[0],
                              r.geo_he[0], *i.ego_command, *i.follower_command,
                              *i.ego_twist, *i.follower_twist, r.obs[0, 0], slip[0], slip[1]))
            self._add_trail(s.payload[:2])

    def on_event(self, episode, kind: str, data: dict) -> None:
        if kind in ("reset", "path"):
            self._restart(episode)

    # ------------------------------------------------------------------------ reading
    def errors(self) -> np.ndarray:
        """(N, 5): t, paper CTE, paper HE, geometric CTE, geometric HE (last 60 s)."""
        return self.rows()[:, :5]

    def rows(self) -> np.ndarray:
        """(N, len(COLUMNS)): every plotted quantity per step (last 60 s)."""
        with self._lock:
            return self._errors.ordered()

    def trail(self) -> np.ndarray:
        """(N, 2): the payload's recent positions, 2 cm apart."""
        with self._lock:
            return self._trail.ordered()

    # ---------------------------------------------------------------------- internals
    def _restart(self, episode) -> None:
        with self._lock:
            self._errors.clear()
            self._trail.clear()
            self._add_trail(episode.world.state().payload[:2])

    def _add_trail(self, xy) -> None:
        last = self._trail.last()
        if last is None or math.hypot(xy[0] - last[0], xy[1] - last[1]) >= TRAIL_SPACING:
            self._trail.add(xy)
