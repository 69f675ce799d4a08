"""The teleop page (``/teleop``) and its websocket (``/teleop/ws``): hold-to-drive from a
keyboard, a gamepad or a phone's touch joystick.

viser's client has no key-up or gamepad events, so driving that stops the moment a key is
let go needs client code of our own: a plain HTML + JS page (``app/ui/static/``, no build
step) served by the app behind the same access gate as viser (:mod:`app.ui.access`). While
a key, pad stick or the touch joystick is held, the page sends the stick position at 20 Hz
(never relying on key auto-repeat); key-up, loss of focus, a hidden tab or a closed
websocket stop the drive at once, and the teleop's 0.5 s command timeout is the safety net
behind all of them.

**The driver lock.** A teleop page is a client of the :class:`~app.ui.clients.ControlLock`
in its own right ("teleop page N"), like another browser tab: with a driver link (or on
loopback) it gets control when nobody has it and can *Take control* on purpose (the
previous driver is told and its drive ends); a viewer link watches only and cannot take it.
It does not borrow a browser tab's control through a shared cookie: a driver link's cookie
names a link, not a person, so that could let one person's tab drive for another's. Every
message is checked on the server (:mod:`app.ui.teleop_protocol`), and every command goes
through :class:`~app.ui.actions.Actions` with the page's own client id, so the lock check
is the one the panels use. The page drives only in Manual mode, which it switches to only
when asked to (its *Switch to Manual* button, or the pad's Start button).
"""

from __future__ import annotations

import asyncio
import collections
import http
import itertools
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

import websockets
from websockets.datastructures import Headers
from websockets.http11 import Response

from app.limits import LimitError
from app.ui.access import DRIVER, Access
from app.ui.actions import Actions, UserError
from app.ui.clients import NotInControl, client_label
from app.ui.runner import MODE_LABELS, RunnerError
from app.ui.teleop_protocol import Command, ProtocolError, error_message, parse, state_message

PAGE_PATH = "/teleop"
SOCKET_PATH = "/teleop/ws"
STATIC = Path(__file__).with_name("static")
FILES = {PAGE_PATH: ("teleop.html", "text/html; charset=utf-8"),
         f"{PAGE_PATH}/teleop.js": ("teleop.js", "application/javascript; charset=utf-8"),
         f"{PAGE_PATH}/teleop.css": ("teleop.css", "text/css; charset=utf-8")}
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; "
       "img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
STATE_PERIOD = 0.1  # s between state messages to a page
RATE, BURST = 40.0, 40.0  # messages a second per page (it sends 20), and the burst allowed
ERROR_GAP = 0.25  # s between two error messages to a page


def static_page(name: str, mime: str):
    """A responder for one static file (read now: a missing file fails at start)."""
    body = (STATIC / name).read_bytes()

    def respond() -> Response:
        return Response(http.HTTPStatus.OK.value, "OK", Headers([
            ("Content-Type", mime), ("Content-Length", str(len(body))),
            ("Cache-Control", "no-cache"), ("Content-Security-Policy", CSP),
            ("X-Content-Type-Options", "nosniff")]), body)

    return respond


def teleop_url(app_url: str) -> str:
    """The teleop page's URL beside the app's (``?token=`` kept: a phone needs it)."""
    u = urlsplit(app_url)
    return urlunsplit((u.scheme, u.netloc, PAGE_PATH, u.query, ""))


class TeleopLink:
    """Serves the page and its websocket; one :class:`TeleopSession` per open page."""

    def __init__(self, actions: Actions, clock: Callable[[], float] = time.monotonic,
                 name_of: Callable[[int], str] = client_label):
        self.actions = actions
        self.name_of = name_of  # how people see a client (the app's client names)
        self.clock = clock  # paces each page's message allowance
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self.sessions: dict[int, TeleopSession] = {}
        self.counts: collections.Counter = collections.Counter()  # accepted, by type
        self.rejected = 0  # messages refused as malformed or too many
        self.refused = 0  # well-formed commands refused (not in control, wrong mode...)
        self.errors: list[str] = []  # unexpected exceptions (bounded)

    def install(self, access: Access) -> TeleopLink:
        for path, (name, mime) in FILES.items():
            access.add_page(path, static_page(name, mime))
        access.add_socket(SOCKET_PATH, self.serve)
        return self

    async def serve(self, connection, role: str) -> None:
        session = TeleopSession(self, connection, role, -next(self._ids))
        with self._lock:
            self.sessions[session.cid] = session
        try:
            await session.run()
        finally:
            with self._lock:
                self.sessions.pop(session.cid, None)

    def note(self, what: str, cmd: Command | None = None, exc: Exception | None = None) -> None:
        with self._lock:
            if what == "accepted" and cmd is not None:
                self.counts[cmd.kind] += 1
                if cmd.moving:
                    self.counts["moving"] += 1
            elif what == "rejected":
                self.rejected += 1
            elif what == "refused":
                self.refused += 1
            elif exc is not None and len(self.errors) < 100:
                self.errors.append(f"{type(exc).__name__}: {exc}")


class TeleopSession:
    """One open teleop page: its lock membership, its messages, its state updates."""

    def __init__(self, link: TeleopLink, ws, role: str, cid: int):
        self.link, self.ws, self.role, self.cid = link, ws, role, cid
        self.actions = link.actions
        self.label = client_label(cid)
        self._tokens, self._token_t = BURST, link.clock()
        self._error_t = -math.inf

    async def run(self) -> None:
        await asyncio.to_thread(self.actions.lock.connect, self.cid, self.role == DRIVER)
        sender = asyncio.create_task(self._states())
        try:
            async for raw in self.ws:
                await self.handle(raw)
        except websockets.ConnectionClosed:
            pass
        finally:
            sender.cancel()
            self.actions.release(self.cid)  # the page is gone: stop now if it was driving
            self._leave()

    def _leave(self) -> None:
        """Leave the lock (which hands control on, with viser calls): off the event loop,
        or here when the loop is shutting down."""
        try:
            asyncio.get_running_loop().run_in_executor(None, self.actions.client_left,
                                                       self.cid)
        except RuntimeError:  # the server is stopping: no executor any more
            self.actions.client_left(self.cid)

    def _allow(self) -> bool:
        now = self.link.clock()
        self._tokens = min(BURST, self._tokens + (now - self._token_t) * RATE)
        self._token_t = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    async def handle(self, raw) -> None:
        """One frame from the page: checked, then acted on or answered with an error."""
        try:
            cmd = parse(raw)
        except ProtocolError as exc:
            self.link.note("rejected")
            await self._error(str(exc))
            return
        if cmd.kind != "release" and not self._allow():  # a release is always honoured
            self.link.note("rejected")
            await self._error(f"too many messages (at most {RATE:g} a second)")
            return
        try:
            await self._act(cmd)
        except (NotInControl, UserError, LimitError, RunnerError) as exc:
            self.link.note("refused")
            await self._error(str(exc))
            return
        except Exception as exc:  # never let a page take the app down
            self.link.note("error", exc=exc)
            await self._error(f"{type(exc).__name__}: {exc}")
            return
        self.link.note("accepted", cmd)
        if cmd.kind not in ("drive", "release"):
            await self._send_state()  # quick feedback for a button

    async def _act(self, cmd: Command) -> None:
        a, cid = self.actions, self.cid
        if cmd.kind == "drive":
            await self._drive(cmd)
        elif cmd.kind == "release":
            a.release(cid)
        elif cmd.kind == "stop":
            await asyncio.to_thread(a.stop, cid)
        elif cmd.kind == "take":
            await asyncio.to_thread(a.take_control, cid)
        elif cmd.kind == "mode":
            await asyncio.to_thread(a.set_mode, cid, cmd.mode)
        elif cmd.kind == "follower":
            await asyncio.to_thread(lambda: a.set_follower(cid, mode=cmd.mode))

    async def _drive(self, cmd: Command) -> None:
        a = self.actions
        a.lock.check(self.cid)
        snap = a.runner.snapshot
        if snap.mode != "manual":
            raise UserError(f"{MODE_LABELS.get(snap.mode, snap.mode)} mode: the page drives in "
                            f"Manual mode only (press Switch to Manual)")
        if cmd.moving and not snap.running:
            if snap.dropped:
                raise UserError("the payload has dropped: press Reset on the main page")
            await asyncio.to_thread(a.play, self.cid)
        a.drive(self.cid, cmd.forward, cmd.turn)

    # ------------------------------------------------------------------ to the page
    async def _states(self) -> None:
        try:
            while True:
                await self._send_state()
                await asyncio.sleep(STATE_PERIOD)
        except websockets.ConnectionClosed:
            pass

    async def _send_state(self) -> None:
        lock = self.actions.lock
        owner = lock.owner
        mine = lock.is_owner(self.cid)
        await self.ws.send(state_message(
            self.actions.runner.snapshot, you=self.label, role=self.role, in_control=mine,
            owner=None if owner is None else self.link.name_of(owner),
            may_take=self.role == DRIVER and not mine))

    async def _error(self, text: str) -> None:
        now = time.monotonic()
        if now - self._error_t < ERROR_GAP:
            return
        self._error_t = now
        try:
            await self.ws.send(error_message(text))
        except websockets.ConnectionClosed:
            pass


__all__ = ["FILES", "PAGE_PATH", "SOCKET_PATH", "TeleopLink", "TeleopSession", "teleop_url"]
