"""Grab the payload or either robot with the mouse, as MuJoCo's viewer does with Ctrl-drag.

Every drawn node of the three bodies (a robot's wheel, leg or bar grabs that robot) gets the
same drag callbacks, for a plain left-drag and a Ctrl-left-drag. A drag's start grabs the
body at the clicked point with the world's spring (:class:`~app.sim.spring.Spring`, on the
physics thread), each update moves the spring's target to the pointer (on the camera-aligned
drag plane), and the end lets go. The spring is also let go when its client loses control or
leaves (:class:`~app.ui.handover.Holdings` ends it at every change of owner; viser sends a
drag's end for a client that disconnects mid-drag too).

What the browser sends is checked on the server: the body is the one the dragged node
belongs to (the server's own list), the client must hold the control lock for a grab, and
points must be three finite coordinates, clamped to the arena (:mod:`app.ui.actions`); the
world refuses a grab point that is not on the body and caps the force
(:data:`app.limits.PUSH_MAX_FORCE`).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future

from app.ui.actions import Actions
from app.ui.clients import NotInControl
from app.ui.handover import Holdings

MODIFIERS = (None, "cmd/ctrl")  # a plain drag, and MuJoCo's Ctrl-drag


class Grabs:
    """The mouse-spring drags of every client (one code path for the three bodies)."""

    def __init__(self, actions: Actions, holdings: Holdings,
                 tell: Callable[[int, str], None] = lambda cid, text: None):
        self.actions = actions
        self.holdings = holdings
        self.tell = tell  # a one-line note to a client whose grab was refused

    def attach(self, handle, body: str) -> None:
        """Make the scene node ``handle`` (part of ``body``) grabbable."""
        for modifier in MODIFIERS:
            @handle.on_drag("left", modifier=modifier)
            async def _(event, body=body) -> None:  # async: phases arrive in order
                self.on_drag(event, body)

    def on_drag(self, event, body: str) -> None:
        """One phase of a drag on ``body`` (what viser calls for a browser's drag)."""
        cid = event.client_id
        if event.phase == "start":
            self._start(cid, body, event.start_position)
            return
        if self.holdings.spring_holder != cid:
            return  # not this client's grab (or it lost control meanwhile)
        try:
            if event.phase == "update":
                self.actions.push_move(cid, event.end_position)
            else:
                self.release(cid)
        except (ValueError, TypeError):
            pass  # a bad pointer position: the spring keeps its last target

    def _start(self, cid: int, body: str, point) -> None:
        try:
            fut = self.actions.push_start(cid, body, point)
        except NotInControl as exc:
            self.tell(cid, f"grab: {exc}")
            return
        except (ValueError, TypeError) as exc:
            self.tell(cid, str(exc))
            return
        self.holdings.spring(cid, body)
        fut.add_done_callback(lambda f: self._refused(cid, f))

    def _refused(self, cid: int, fut: Future) -> None:
        """The world refused the grab (the point was not on the body): say why."""
        exc = fut.exception()
        if exc is not None:
            if self.holdings.spring_holder == cid:
                self.holdings.spring(None)
            self.tell(cid, str(exc))

    def release(self, cid: int) -> None:
        """Let go of ``cid``'s grab (mouse-up)."""
        if self.holdings.spring_holder == cid:
            self.holdings.spring(None)
            self.actions.push_end(cid)


__all__ = ["Grabs", "MODIFIERS"]
