"""A replay as everyone sees it: a banner for every client, and for the client that replays,
read-outs and plots that follow the replay's time instead of the live run.

One replay at a time holds the shared scene (:class:`~app.ui.handover.Holdings`).
:class:`ReplayView` remembers which, as the app draws its frames
(:meth:`ReplayView.frame`), so that

- every client's panel (viewers included) shows "Replay of <session> at t = ..." while it
  runs (:meth:`ReplayView.banner`, the session name escaped);
- the replaying client's status, metrics table and command read-outs come from the
  replayed frame, its metrics (RMSE and max) from the recorded errors of the replayed run
  up to the frame, through the same :class:`~app.metrics.TrackingMetrics` as the live run;
- its plots get the rows of :data:`app.ui.history.COLUMNS` from the recording
  (:func:`replay_rows`), the same quantities the live history holds;
- every client's session list refreshes when a recording closes (:meth:`sessions_changed`).

:func:`build_sessions` builds a client's Sessions tab (recording, replay, downloads) and
wires it to the app.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import numpy as np
import viser

from app.metrics import TrackingMetrics
from app.session.replay import Replay
from app.sim.state import payload_on_bars
from app.ui.access import DRIVER
from app.ui.clients import NotInControl
from app.ui.history import HISTORY_SECONDS
from app.ui.snapshot import Snapshot
from app.ui.text import md

RUN_START_EVENTS = ("reset", "path")  # the live metrics and history start afresh on these


def replay_rows(replay: Replay, lo: int, hi: int) -> np.ndarray:
    """Rows ``lo`` to ``hi`` (exclusive) of a recording with the columns of
    :data:`app.ui.history.COLUMNS`: all of them recorded, but for the payload's place on the
    bars, which comes from the recorded poses through the world's own definition."""
    s = replay.session
    sl = slice(lo, hi)
    slip = payload_on_bars(s.ego[sl], s.follower[sl], s.payload[sl])
    return np.column_stack([s.t[sl], s.errors[sl, :4], s.cmd_ego[sl], s.cmd_follower[sl],
                            s.exec_ego[sl], s.exec_follower[sl], s.obs[sl, 0], slip])


@dataclass
class _Active:
    owner: int
    name: str
    replay: Replay
    run_starts: np.ndarray  # frame index where each run of the recording starts
    snap: Snapshot | None = None
    metrics: TrackingMetrics | None = None
    fed: tuple[int, int] = (-1, -1)  # (run start, next frame) the metrics have seen


class ReplayView:
    """Which replay holds the shared scene, and what it shows beyond the scene."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._active: _Active | None = None
        self.sessions_version = 0  # bumped when a recording closes

    # ------------------------------------------------------------------ the app's side
    def frame(self, owner: int, name: str, replay: Replay, snap: Snapshot) -> Snapshot:
        """Client ``owner``'s replay of ``name`` shows ``snap`` now (a frame of
        ``replay``); returns it with the replayed run's metrics up to that frame."""
        with self._lock:
            a = self._active
            if a is None or a.owner != owner or a.replay is not replay:
                starts = [0] + [int(np.searchsorted(replay.times, e.t, side="right"))
                                for e in replay.events if e.kind in RUN_START_EVENTS]
                a = self._active = _Active(owner, str(name), replay,
                                           np.unique(np.array(starts)))
            snap = replace(snap, metrics=self._metrics(a, snap.steps - 1))
            a.snap = snap
            return snap

    def closed(self, owner: int) -> None:
        with self._lock:
            if self._active is not None and self._active.owner == owner:
                self._active = None

    def sessions_changed(self) -> None:
        self.sessions_version += 1

    # ------------------------------------------------------------------ what clients see
    @property
    def owner(self) -> int | None:
        a = self._active
        return None if a is None else a.owner

    def banner(self) -> str:
        """One Markdown line for every client while a replay runs, else ""."""
        a = self._active
        if a is None or a.snap is None:
            return ""
        return (f"**Replay of {md(a.name)} at t = {a.snap.time:.1f} s** "
                f"(of {a.replay.duration:.1f} s): the scene shows the recording")

    def snapshot(self, cid: int) -> Snapshot | None:
        """The replayed frame, for the client that replays it (None for the others)."""
        a = self._active
        return a.snap if a is not None and a.owner == cid else None

    def rows(self, cid: int) -> np.ndarray | None:
        """The plot rows of the replayed run up to the frame shown (the last 60 s), for the
        client that replays it (None for the others)."""
        with self._lock:
            a = self._active
            if a is None or a.owner != cid or a.snap is None:
                return None
            i = a.snap.steps - 1
            t = float(a.replay.times[i])
            lo = max(self._run_start(a, i), a.replay.index_at(t - HISTORY_SECONDS))
            return replay_rows(a.replay, lo, i + 1)

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _run_start(a: _Active, i: int) -> int:
        k = int(np.searchsorted(a.run_starts, i, side="right")) - 1
        return int(a.run_starts[max(k, 0)])

    def _metrics(self, a: _Active, i: int) -> dict:
        """TrackingMetrics over the recorded errors from the run's start to frame ``i``
        (fed on from where it was when the replay moves forward)."""
        start = self._run_start(a, i)
        if a.metrics is None or a.fed[0] != start or a.fed[1] > i + 1:
            a.metrics, a.fed = TrackingMetrics(), (start, start)
        s = a.replay.session
        new = slice(a.fed[1], i + 1)
        e = s.errors[new]
        a.metrics.add_many(s.t[new], e[:, 0], e[:, 1], e[:, 2], e[:, 3])
        a.fed = (start, max(a.fed[1], i + 1))
        return a.metrics.summary()


# ---------------------------------------------------------------------- per client panel
def shown(panel, snap: Snapshot, history: np.ndarray | None
          ) -> tuple[Snapshot, np.ndarray | None]:
    """What ``panel`` (a ClientPanel) shows in its read-outs and plots: the replayed frame
    and rows while its client replays a session, else the live ``snap`` and ``history``."""
    view = getattr(panel.app, "replay_view", None)
    replayed = view.snapshot(panel.cid) if view is not None else None
    if replayed is None:
        return snap, history
    return replayed, view.rows(panel.cid) if history is not None else None


def sync_panel(panel) -> None:
    """The banner of ``panel`` (a ClientPanel) and its session list (refreshed when a
    recording closed)."""
    view = getattr(panel.app, "replay_view", None)
    if view is None:
        return
    text = view.banner()
    if panel._written.get("replay_banner") != text:
        panel._written["replay_banner"] = text
        panel.replay_md.content = text
        panel.replay_md.visible = bool(text)
    replay = getattr(panel, "replay", None)
    if replay is not None and panel._written.get("sessions") != view.sessions_version:
        panel._written["sessions"] = view.sessions_version
        replay.refresh()


def build_sessions(panel, gui) -> None:
    """The Sessions tab of ``panel`` (a ClientPanel): recording, replay with a timeline,
    downloads (MCAP, ROS bag, CSV)."""
    from app.ui.replay_panel import ReplayPanel

    app = panel.app
    panel.rec_md = gui.add_markdown("")
    panel.new_rec = panel._ctl(gui.add_button(
        "Start a new recording", icon=viser.Icon.PLAYER_RECORD,
        hint="Close this session file (so it can be downloaded) and record on in a new one"))

    def new_recording(cid, event) -> None:
        panel.actions.lock.check(cid)
        file = app.new_recording()  # every client's list refreshes (sync_panel)
        panel.replay.refresh()  # this one's at once
        panel.notify("Recording", f"now recording to {file.name}", color="green")

    panel.new_rec.on_click(panel._guard(new_recording))

    def on_open() -> None:  # a replay takes over the shared scene: drivers only
        panel.actions.lock.check(panel.cid)
        app.pause_live_scene(panel.cid,
                             close=lambda: panel.replay.close(widgets=not panel._closed))

    def may_download() -> None:  # exports cost CPU: driver links only
        if panel.role != DRIVER:
            raise NotInControl("downloads need a driver link")

    def show(snap: Snapshot) -> None:
        rp = panel.replay
        replay = rp.replay
        if replay is not None:
            app.show_replay_frame(panel.cid, rp.name, replay, snap)

    panel.replay = ReplayPanel(gui, sessions_dir=app.sessions_dir,
                               template=lambda: panel.actions.runner.snapshot, show=show,
                               on_open=on_open,
                               on_close=lambda: app.resume_live_scene(panel.cid),
                               may_download=may_download)
    # The list was just read: a refresh for a recording that closed before this client came
    # would reset what its user picked meanwhile (a first sync can come seconds later).
    view = getattr(app, "replay_view", None)
    if view is not None:
        panel._written["sessions"] = view.sessions_version


__all__ = ["ReplayView", "replay_rows", "shown", "sync_panel", "build_sessions"]
