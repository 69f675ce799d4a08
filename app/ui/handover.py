"""What a client holds, and its end when that client loses control.

A client in control can hold things that outlive a single message: the drive ball (a drag
drives until it ends), the mouse spring (a grab of the payload or a robot), a replay of a
session in the shared scene, a drawing, an armed bump click. Losing control (another
client takes it, the client disconnects, its tab is closed) ends all of them at once, so
nothing keeps driving the pair on behalf of a client that can no longer stop it:

- a drag on the drive ball is not a drive without timeout: the UI thread re-sends it every
  0.1 s (:meth:`Holdings.tick`) while its client is connected and in control, and the
  teleop's 0.5 s timeout stops the pair when the re-sending stops;
- at every change of owner the drive (any source) and the spring end on the physics thread
  before the new owner's first command, the old owner's replay closes (the live scene comes
  back) and its drawing and bump click are dropped;
- the new owner is told what it inherited (:func:`inherited`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from app.limits import LIMITS
from app.ui.clients import client_label
from app.ui.runner import MODE_LABELS, SimRunner, Snapshot

REFRESH = 0.1  # s between re-sends of a held drag (the teleop timeout is 0.5 s)


class Holdings:
    def __init__(self, runner: SimRunner, is_live: Callable[[int], bool],
                 is_owner: Callable[[int], bool]):
        self.runner = runner
        self.is_live = is_live  # the client is still connected
        self.is_owner = is_owner
        self._lock = threading.Lock()
        self._drag: tuple[int, float, float] | None = None  # (client, forward, turn)
        self._drag_sent = 0.0
        self._spring: int | None = None
        self._spring_body = "payload"
        self._replay: tuple[int, Callable[[], None]] | None = None

    # ------------------------------------------------------------------ drive ball
    def drag(self, cid: int, forward, turn) -> None:
        """The owner drags the drive ball to (forward, turn); held until :meth:`drag_end`."""
        f, t = LIMITS["stick"].clamp(forward), LIMITS["stick"].clamp(turn)
        with self._lock:
            self._drag = (cid, f, t)
            self._drag_sent = time.monotonic()
        self.runner.teleop_drive(f, t, hold=False)

    def drag_end(self, cid: int) -> None:
        with self._lock:
            mine = self._drag is not None and self._drag[0] == cid
            if mine:
                self._drag = None
        if mine:
            self.runner.teleop_release()

    @property
    def drag_holder(self) -> int | None:
        d = self._drag
        return None if d is None else d[0]

    def tick(self, now: float | None = None) -> None:
        """Keep a held drag alive while its client is connected and in control."""
        now = time.monotonic() if now is None else now
        with self._lock:
            d = self._drag
            if d is None or now - self._drag_sent < REFRESH:
                return
            alive = self.is_live(d[0]) and self.is_owner(d[0])
            if alive:
                self._drag_sent = now
            else:
                self._drag = None
        if alive:
            self.runner.teleop_drive(d[1], d[2], hold=False)

    # ------------------------------------------------------------------ spring
    def spring(self, cid: int | None, body: str | None = None) -> None:
        """``cid`` holds the mouse spring on ``body`` now (None: nobody holds it)."""
        with self._lock:
            self._spring = cid
            self._spring_body = body or self._spring_body

    @property
    def spring_holder(self) -> int | None:
        return self._spring

    # ------------------------------------------------------------------ replay
    def replay_opened(self, cid: int, close: Callable[[], None]) -> None:
        with self._lock:
            previous, self._replay = self._replay, (cid, close)
        if previous is not None and previous[0] != cid:
            previous[1]()

    def replay_closed(self, cid: int) -> None:
        with self._lock:
            if self._replay is not None and self._replay[0] == cid:
                self._replay = None

    @property
    def replay_holder(self) -> int | None:
        r = self._replay
        return None if r is None else r[0]

    # ------------------------------------------------------------------ hand-over
    def release(self, cid: int | None) -> list[str]:
        """End everything ``cid`` holds (and any drive): what ended, for the new owner."""
        ended = []
        with self._lock:
            if self._drag is not None and self._drag[0] == cid:
                ended.append("its drag of the drive ball")
            self._drag = None
            if self._spring == cid and cid is not None:
                ended.append(f"its grab of the {self._spring_body}")
            self._spring = None
            replay = self._replay if self._replay and self._replay[0] == cid else None
            if replay is not None:
                self._replay = None
        stick = self.runner.snapshot.teleop_stick
        if stick != (0.0, 0.0) and not ended:
            ended.append("its drive")
        self.runner.teleop_release()
        self.runner.push_end()
        if replay is not None:
            ended.append("its replay")
            replay[1]()
        return ended


def inherited(snap: Snapshot, before: int | None, ended: list[str],
              who: str | None = None) -> str:
    """One line for the new owner: the state it takes over and what was ended
    (``who``: what people call the previous driver)."""
    mode = MODE_LABELS.get(snap.mode, snap.mode)
    state = (f"running at {snap.speed:g}x" if snap.running
             else f"paused ({snap.pause_reason})" if snap.pause_reason else "paused")
    text = f"{mode} mode, {state}, t = {snap.time:.1f} s, path {snap.path.source}"
    if snap.dropped:
        text += ", payload dropped"
    if ended:
        who = who or (client_label(before) if before is not None else "the previous driver")
        text += f"; ended {who}'s " + ", ".join(e.removeprefix("its ") for e in ended)
    return text


__all__ = ["Holdings", "inherited", "REFRESH"]
