"""Replay and export panel for the browser (self-contained; the app wires it in).

Wiring, in the app (one panel per client, or one shared)::

    from app.ui.replay_panel import ReplayPanel

    with tabs.add_tab("Replay", viser.Icon.PLAYER_TRACK_NEXT):
        panel = ReplayPanel(client.gui, sessions_dir=ROOT / "sessions",
                            template=lambda: runner.snapshot,     # the live snapshot
                            show=lambda snap: scene.sync(snap),   # draw a replay frame
                            on_open=pause_live_sync, on_close=resume_live_sync)

The panel lists ``*.session.jsonl`` files, opens one with :class:`~app.session.replay.Replay`,
plays it (0.25x-4x) or scrubs it with a timeline slider, and turns each frame into a
:class:`~app.ui.runner.Snapshot` (:func:`snapshot_from_frame`: the live snapshot with the
recorded qpos, errors, path, bumps and frictions) that it hands to ``show``, which draws it
through the same scene code as the live simulation.
While a replay is open the app should stop syncing live snapshots (``on_open`` /
``on_close``). The download buttons export the selected session as MCAP, ROS 1 bag or CSV
and send the file to the browser, which saves it at once (one click); a session still being
recorded is refused with a message.

Everything a browser sends is checked here: the session name must be one the server lists
(plain ``*.session.jsonl`` regular files in the folder, no links), the file is read with a
size limit, the speed and the playback button must be one of the panel's own choices, and
text shown in the status line is escaped (:func:`app.ui.text.md`).
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.limits import SESSION_MAX_BYTES_UI, choose
from app.paths import TrackedPath
from app.safefiles import check_input
from app.session.replay import Replay
from app.ui.text import md

PLAY_HZ = 25.0
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
PLAYBACK = ("Play", "Pause", "Close")
DOWNLOADS = {"MCAP": "mcap", "ROS bag": "bag", "CSV": "csv"}
_EXPORT_LOCK = threading.Lock()  # one export at a time, whichever client asks
SESSION_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,120}\.session\.jsonl$")
REPLAY_PATH_VERSION = -1_000_000  # negative versions never collide with the live runner's


class FrameCache:
    """Per-replay data that :func:`snapshot_from_frame` needs (TrackedPath objects)."""

    def __init__(self, replay: Replay):
        self.replay = replay
        self._paths: dict[int, tuple[TrackedPath, int]] = {}

    def path_at(self, t: float, fallback: TrackedPath) -> tuple[TrackedPath, int]:
        pts = self.replay.path_at(t)
        if pts is None or len(pts) < 2:
            return fallback, REPLAY_PATH_VERSION
        key = id(pts)
        if key not in self._paths:
            version = REPLAY_PATH_VERSION - len(self._paths) - 1
            self._paths[key] = (TrackedPath(pts, "replay"), version)
        return self._paths[key]


def snapshot_from_frame(cache: FrameCache, index: int, template, seq: int):
    """The live ``template`` Snapshot with everything the recording knows at ``index``."""
    replay = cache.replay
    f = replay.frame(index)
    scene = replay.scene_at(f.t)
    path, version = cache.path_at(f.t, template.path)
    size = scene["payload_size"] or template.payload_size
    bumps = tuple((b.get("id", i), b["x"], b["y"], b["yaw"], b["height"], b["length"])
                  for i, b in enumerate(scene["bumps"]))
    progress = f.progress if np.isfinite(f.progress) else 0.0
    return replace(
        template, seq=seq, time=f.t, steps=index + 1, running=False, mode="replay",
        pause_reason="replay", qpos=f.qpos, payload_pos=np.array(f.payload[:3]),
        payload_size=tuple(size), planar=np.array([[p[0], p[1], p[5]] for p in
                                                   (f.ego, f.follower, f.payload)]),
        command=np.array(f.action), ego_twist=tuple(f.cmd_ego),
        follower_twist=tuple(f.cmd_follower), paper_cte=f.paper_cte, paper_he=f.paper_he,
        geo_cte=f.geo_cte, geo_he=f.geo_he,
        nearest=max(0, int(replay.session.nearest[index])), progress=progress,
        completion=min(1.0, max(0.0, progress / path.length)) if path.length else 0.0,
        dropped=f.dropped, leg_targets=(float(f.leg[0]), float(f.leg[1])),
        ground_friction=scene["ground_friction"] or template.ground_friction,
        payload_friction=scene["payload_friction"] or template.payload_friction,
        bumps=bumps, path=path, path_version=version, push=None,
        message=f"replay {f.t:.2f} / {replay.duration:.2f} s")


class ReplayPanel:
    """Open, play, scrub and export recorded sessions."""

    def __init__(self, gui, *, sessions_dir: str | Path, template: Callable[[], object],
                 show: Callable[[object], None], on_open: Callable[[], None] | None = None,
                 on_close: Callable[[], None] | None = None,
                 may_download: Callable[[], None] | None = None,
                 limit: int = SESSION_MAX_BYTES_UI):
        self.gui = gui
        self.dir = Path(sessions_dir)
        self.may_download = may_download or (lambda: None)  # raises to refuse
        self.limit = int(limit)
        self.template = template
        self.show = show
        self.on_open = on_open or (lambda: None)
        self.on_close = on_close or (lambda: None)
        self.replay: Replay | None = None
        self.name = ""  # the open session's file name
        self.cache: FrameCache | None = None
        self.t = 0.0
        self.speed = 1.0
        self.playing = False
        self._seq = 10 ** 9
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._build()

    # --------------------------------------------------------------------- widgets
    def sessions(self) -> list[str]:
        """The sessions a client may pick: plain names of regular files in the folder."""
        if not self.dir.is_dir():
            return []
        return sorted((p.name for p in self.dir.glob("*.session.jsonl")
                       if SESSION_NAME.match(p.name) and not p.is_symlink() and p.is_file()),
                      reverse=True)

    def _build(self) -> None:
        gui = self.gui
        self.status = gui.add_markdown("No session open.")
        self.file_dd = gui.add_dropdown("Session", tuple(self.sessions() or ["(none)"]))
        self.refresh_btn = gui.add_button("Refresh list")
        self.open_btn = gui.add_button("Open")
        self.play_btn = gui.add_button_group("Playback", PLAYBACK)
        self.speed_dd = gui.add_dropdown("Replay speed", SPEEDS, initial_value="1x")
        self.slider = gui.add_slider("Time (s)", 0.0, 1.0, 0.02, 0.0, disabled=True)
        self.export_group = gui.add_button_group("Download", tuple(DOWNLOADS))
        self.refresh_btn.on_click(lambda e: self.refresh())
        self.open_btn.on_click(lambda e: self._guarded(self.open_selected))
        self.play_btn.on_click(lambda e: self._guarded(lambda: self._on_playback(e.target.value)))
        self.speed_dd.on_update(lambda e: self._set_speed(e.target.value))
        self.slider.on_update(self._on_slider)
        self.export_group.on_click(lambda e: self._guarded(lambda: self._download(e)))

    def refresh(self) -> None:
        self.file_dd.options = tuple(self.sessions() or ["(none)"])

    def _guarded(self, fn) -> None:
        try:
            fn()
        except (OSError, ValueError) as exc:
            self.status.content = f"**Not done:** {md(str(exc).replace(str(self.dir), ''))}"

    def _selected(self) -> Path:
        """The selected session, if it is one the server lists (the browser can send any
        value for a dropdown), a regular file within the size limit."""
        name = self.file_dd.value
        if not name or name == "(none)":
            raise ValueError("no session selected (record one first)")
        name = choose(name, self.sessions(), "session")
        return check_input(self.dir / name, self.limit)

    # ---------------------------------------------------------------------- replay
    def open(self, file: str | Path) -> Replay:
        replay = Replay.load(file, self.limit)
        if len(replay) == 0:
            raise ValueError(f"{file}: the session has no frames")
        self.on_open()  # may refuse (a watcher cannot take over the shared scene)
        with self._lock:
            self.replay, self.cache = replay, FrameCache(replay)
            self.name = Path(file).name
            self.t = replay.start
        self.slider.min, self.slider.max = replay.start, max(replay.duration,
                                                              replay.start + 0.02)
        self.slider.disabled = False
        warn = f" ({replay.warnings[0]})" if replay.warnings else ""
        self.status.content = (f"**{md(Path(file).name)}**: {replay.duration:.1f} s, "
                               f"{len(replay)} frames{md(warn)}")
        self.seek(self.t)
        return replay

    def open_selected(self) -> None:
        self.open(self._selected())

    def seek(self, t: float) -> None:
        with self._lock:
            if self.replay is None:
                return
            i = self.replay.index_at(t)
            self.t = float(self.replay.times[i])
            self._seq += 1
            snap = snapshot_from_frame(self.cache, i, self.template(), self._seq)
        self.show(snap)

    def play(self) -> None:
        if self.replay is None:
            raise ValueError("open a session first")
        if self.t >= self.replay.duration - 1e-9:
            self.t = self.replay.start
        self.playing = True
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="replay", daemon=True)
            self._thread.start()

    def pause(self) -> None:
        self.playing = False

    def close(self, widgets: bool = True) -> None:
        """Stop and close the replay (``widgets=False``: its client is gone, do not
        update its GUI)."""
        self.playing = False
        self._stop.set()
        with self._lock:
            was_open = self.replay is not None
            self.replay = self.cache = None
        if widgets:
            self.slider.disabled = True
            self.status.content = "No session open."
        if was_open:
            self.on_close()

    def _loop(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(1.0 / PLAY_HZ)
            now = time.monotonic()
            dt, last = now - last, now
            if not self.playing or self.replay is None:
                continue
            t = self.t + dt * self.speed
            if t >= self.replay.duration:
                t, self.playing = self.replay.duration, False
            self.seek(t)
            self.slider.value = round(self.t, 2)

    def _on_playback(self, value: str) -> None:
        action = choose(value, PLAYBACK, "playback")
        {"Play": self.play, "Pause": self.pause, "Close": self.close}[action]()

    def _set_speed(self, value: str) -> None:
        try:
            self.speed = float(choose(value, SPEEDS, "replay speed").rstrip("x"))
        except ValueError as exc:
            self.status.content = f"**Not done:** {md(exc)}"

    def _on_slider(self, event) -> None:
        if getattr(event, "client_id", None) is None:  # our own update while playing
            return
        try:
            t = float(event.target.value)
        except (TypeError, ValueError):
            return
        if math.isfinite(t):
            self.playing = False
            self.seek(t)

    # ----------------------------------------------------------------------- export
    def _download(self, event) -> None:
        from app.session.export import export_bytes

        fmt = DOWNLOADS[choose(event.target.value, DOWNLOADS, "download")]
        self.may_download()
        file = self._selected()
        if not _EXPORT_LOCK.acquire(blocking=False):  # one export at a time (CPU)
            raise ValueError("another download is being prepared; try again in a moment")
        try:
            data, name = export_bytes(file, fmt)
        finally:
            _EXPORT_LOCK.release()
        if event.client is not None:  # saved at once: no second click on a link
            event.client.send_file_download(name, data, save_immediately=True)
        self.status.content = f"Sent **{md(name)}** ({len(data) / 1e6:.1f} MB)."
