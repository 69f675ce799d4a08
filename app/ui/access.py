"""Who may connect to the web app, and as what: access tokens and two roles.

Loopback binds (127.0.0.0/8, ::1, localhost) need nothing: every client is a *driver* (may
take control), as before. Any other bind address, or a token given explicitly, turns
tokens on: a *driver token* (may take control) and a *viewer token* (watch only), generated
at start unless given (``--token``, ``--viewer-token``); ``--open-demo`` lets clients with
no token watch. Links look like ``http://HOST:PORT/?token=...``; the page answers with a
redirect to ``/`` that stores the token in an HttpOnly cookie, which the browser sends with
its websocket handshake (viser's client drops the query from the websocket URL). Headless
clients may pass ``?token=`` on the websocket URL itself.

viser 1.1.1 has no hook to refuse a connection, so :meth:`Access.serving` wraps the one
websockets call viser makes to listen (``websockets.asyncio.server.serve``) while the
:class:`viser.ViserServer` is constructed: every HTTP request and websocket handshake then
goes through :meth:`Access.check_request` first, and a refused one gets a 401/403 answer
before any state exists for it (no websocket, no scene, no GUI). The wrapper also lowers
viser's 50 MB message limit (uploads arrive in 512 KB parts) and pings clients often
enough that a vanished network connection is noticed within 6 s.

Pages and websockets of the app's own (the teleop page, :mod:`app.ui.teleop_link`) sit
behind the same gate: :meth:`Access.add_page` serves a page at a path, and
:meth:`Access.add_socket` hands websocket handshakes to a path to the app's handler instead
of viser's, with the role the gate gave the connection.
"""

from __future__ import annotations

import contextlib
import contextvars
import hmac
import http
import ipaddress
import re
import secrets
import socket
import threading
import weakref
from collections.abc import Awaitable, Callable, Iterator
from dataclasses import dataclass
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

import websockets.asyncio.server as ws_server
from websockets.datastructures import Headers
from websockets.http11 import Response

DRIVER = "driver"
VIEWER = "viewer"
MAX_MESSAGE_BYTES = 2 * 1024 * 1024  # one websocket message from a client
MAX_CLIENTS = 64
PING_INTERVAL, PING_TIMEOUT = 2.0, 4.0  # s: a lost network connection ends within 6 s
_TOKEN = re.compile(r"^[A-Za-z0-9_-]{12,128}$")
_SERVE_LOCK = threading.Lock()  # one ViserServer constructed at a time under the wrapper
_role_var: contextvars.ContextVar[str | None] = contextvars.ContextVar("access_role",
                                                                        default=None)

DENIED_PAGE = """<!doctype html><meta charset="utf-8"><title>Diablo pair</title>
<body style="font-family:sans-serif;max-width:36em;margin:4em auto">
<h1>Access link needed</h1><p>This simulator is shared with an access link. Ask the person
who runs it for the link (it ends in <code>?token=...</code>).</p></body>"""


class AccessError(ValueError):
    """A bad token or bind setting (one line)."""


def route(request_path: str) -> str:
    """The path of a request target, without its query ("/teleop?token=x" -> "/teleop")."""
    return urlsplit(request_path).path or "/"


def is_loopback(host: str) -> bool:
    """True when every address ``host`` names is a loopback address."""
    h = host.strip("[]")
    if h in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(h, None)
    except OSError:
        return False
    addrs = {info[4][0] for info in infos}
    return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback
                               for a in addrs)


def _host_name(hostport: str) -> str:
    """The host part of a Host header ("[::1]:8080" -> "::1", "a:80" -> "a")."""
    h = hostport.strip().lower()
    if h.startswith("["):
        return h[1:].split("]", 1)[0]
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


def _loopback_literal(name: str) -> bool:
    """A loopback address or name, without asking DNS (a Host header is the client's)."""
    if name in ("localhost", "localhost.localdomain") or name.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _check_token(token: str, flag: str) -> str:
    if not _TOKEN.match(token):
        raise AccessError(f"{flag}: use 12-128 letters, digits, '-' or '_' (got "
                          f"{len(token)} characters)")
    return token


@dataclass(frozen=True)
class AccessConfig:
    host: str = "127.0.0.1"
    token: str | None = None  # the driver token (--token)
    viewer_token: str | None = None
    open_demo: bool = False  # clients without a token may watch
    require_token: bool | None = None  # None: only off loopback (or when a token is given)


class Access:
    """Roles of connected clients and the check of every HTTP request and handshake."""

    def __init__(self, config: AccessConfig | None = None):
        c = config or AccessConfig()
        self.config = c
        required = c.require_token
        if required is None:
            required = (not is_loopback(c.host) or c.token is not None
                        or c.viewer_token is not None)
        self.required = bool(required)
        self.open_demo = bool(c.open_demo)
        self.driver_token = self.viewer_token = None
        if self.required:
            self.driver_token = _check_token(c.token, "--token") if c.token else \
                secrets.token_urlsafe(18)
            self.viewer_token = (_check_token(c.viewer_token, "--viewer-token")
                                 if c.viewer_token else secrets.token_urlsafe(18))
            if hmac.compare_digest(self.driver_token, self.viewer_token):
                raise AccessError("--viewer-token: must differ from --token")
        self._roles: dict[int, str] = {}
        self._pending: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._lock = threading.Lock()
        self._live = 0
        self.installed = False  # the gate saw the server start (checked by the app)
        self.refused = 0  # handshakes and pages refused
        self._pages: dict[str, Callable[[], Response]] = {}
        self._sockets: dict[str, Callable[[object, str], Awaitable[None]]] = {}

    # ----------------------------------------------------------------- the app's routes
    def add_page(self, path: str, respond: Callable[[], Response]) -> None:
        """Answer GET ``path`` with ``respond()`` (after the gate; a ``?token=`` link to it
        redirects back to it with the cookie set)."""
        self._pages[path] = respond

    def add_socket(self, path: str, handler: Callable[[object, str], Awaitable[None]]
                   ) -> None:
        """Hand websocket connections to ``path`` to ``await handler(connection, role)``
        instead of viser (after the gate, counted among the clients)."""
        self._sockets[path] = handler

    # ----------------------------------------------------------------- roles
    def role_for_token(self, token: str | None) -> str | None:
        if not token or not self.required:
            return None
        t = token.encode()
        if hmac.compare_digest(t, self.driver_token.encode()):
            return DRIVER
        if hmac.compare_digest(t, self.viewer_token.encode()):
            return VIEWER
        return None

    def role(self, client_id: int) -> str | None:
        """The role of a connected client (None: unknown, treated as no access)."""
        with self._lock:
            return self._roles.get(client_id)

    def may_drive(self, client_id: int) -> bool:
        return self.role(client_id) == DRIVER

    def forget(self, client_id: int) -> None:
        with self._lock:
            self._roles.pop(client_id, None)

    # ----------------------------------------------------------------- requests
    def _cookie_name(self, connection) -> str:
        try:
            port = connection.local_address[1]
        except (AttributeError, IndexError, TypeError):
            port = 0
        return f"diablo_access_{port}"

    def _request_role(self, connection, request) -> tuple[str | None, str | None, bool]:
        """(role, query token, came by cookie) for a request."""
        if not self.required:
            return DRIVER, None, False
        query = parse_qs(urlsplit(request.path).query)
        token = (query.get("token") or [None])[0]
        role = self.role_for_token(token)
        if role is not None:
            return role, token, False
        cookie = SimpleCookie()
        try:
            cookie.load(request.headers.get("Cookie", ""))
        except CookieError:
            pass
        morsel = cookie.get(self._cookie_name(connection))
        role = self.role_for_token(morsel.value if morsel else None)
        if role is not None:
            return role, None, True
        return (VIEWER if self.open_demo else None), None, False

    @staticmethod
    def _host_of(value: str) -> str:
        return value.split("//", 1)[-1].split("/", 1)[0].lower()

    def check_request(self, connection, request) -> Response | None:
        """A refusal (HTTP response) for ``request``, or None to let viser answer it."""
        upgrade = request.headers.get("Upgrade", "").lower() == "websocket"
        host = request.headers.get("Host", "")
        origin = request.headers.get("Origin")
        if not self.required and not _loopback_literal(_host_name(host)):
            return self._deny(connection, http.HTTPStatus.FORBIDDEN, "not a loopback host")
        role, token, by_cookie = self._request_role(connection, request)
        if role is None:
            return self._deny(connection, http.HTTPStatus.UNAUTHORIZED, "access link needed",
                              page=not upgrade)
        if upgrade:
            # A browser sends its page's origin: a page from elsewhere may not use the
            # cookie (or, on loopback, reach the app at all).
            if origin is not None and (by_cookie or not self.required) and \
                    self._host_of(origin) != host.lower():
                return self._deny(connection, http.HTTPStatus.FORBIDDEN, "cross-origin")
            with self._lock:
                if self._live >= MAX_CLIENTS:
                    return self._deny(connection, http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      "too many clients")
            self._pending[connection] = role
            return None
        if token is not None:  # a link with ?token=: keep it in a cookie, drop it from the URL
            cookie = (f"{self._cookie_name(connection)}={token}; Path=/; HttpOnly; "
                      f"SameSite=Lax; Max-Age=86400")
            back = route(request.path) if route(request.path) in self._pages else "/"
            return Response(http.HTTPStatus.SEE_OTHER.value, "See Other", Headers([
                ("Location", back), ("Set-Cookie", cookie), ("Cache-Control", "no-store"),
                ("Referrer-Policy", "no-referrer"), ("Content-Length", "0")]), b"")
        return None

    def _deny(self, connection, status: http.HTTPStatus, why: str,
              page: bool = False) -> Response:
        self.refused += 1
        if page:
            body = DENIED_PAGE.encode()
            return Response(status.value, status.phrase, Headers([
                ("Content-Type", "text/html; charset=utf-8"), ("Cache-Control", "no-store"),
                ("Content-Length", str(len(body)))]), body)
        return connection.respond(status, f"{why}\n")

    # ----------------------------------------------------------------- viser
    def _wrap_http(self, inner):
        def process_request(connection, request):
            refused = self.check_request(connection, request)
            if refused is not None:
                return refused
            page = self._pages.get(route(request.path))
            if page is not None and request.headers.get("Upgrade", "").lower() != "websocket":
                response = page()
            else:
                response = inner(connection, request) if inner is not None else None
            if response is not None:
                response.headers["X-Frame-Options"] = "DENY"
                response.headers["Referrer-Policy"] = "no-referrer"
            return response
        return process_request

    def _wrap_handler(self, handler):
        async def gated(connection) -> None:
            role = self._pending.pop(connection, None)
            if role is None:  # cannot happen after check_request; refuse anyway
                await connection.close(1008, "access link needed")
                return
            with self._lock:
                self._live += 1
            _role_var.set(role)
            own = self._sockets.get(route(getattr(connection.request, "path", "/")))
            try:
                if own is not None:
                    await own(connection, role)
                else:
                    await handler(connection)
            finally:
                with self._lock:
                    self._live -= 1
        return gated

    @contextlib.contextmanager
    def serving(self) -> Iterator[None]:
        """Construct a ViserServer inside this: its listener gets the gate."""
        original = ws_server.serve

        def serve(handler, *args, **kwargs):
            kwargs["process_request"] = self._wrap_http(kwargs.get("process_request"))
            kwargs["max_size"] = MAX_MESSAGE_BYTES
            kwargs["ping_interval"], kwargs["ping_timeout"] = PING_INTERVAL, PING_TIMEOUT
            self.installed = True
            return original(self._wrap_handler(handler), *args, **kwargs)

        with _SERVE_LOCK:
            ws_server.serve = serve
            try:
                yield
            finally:
                ws_server.serve = original

    def attach(self, websock_server) -> None:
        """Record each connection's role under viser's client id (viser calls its connect
        callbacks in the handshake's task, where the role is in the context)."""
        def on_connect(conn) -> None:
            role = _role_var.get()
            with self._lock:
                if role is not None:
                    self._roles[conn.client_id] = role

        def on_disconnect(conn) -> None:
            self.forget(conn.client_id)

        websock_server.on_client_connect(on_connect)
        websock_server.on_client_disconnect(on_disconnect)

    # ----------------------------------------------------------------- links
    def links(self, host: str, port: int) -> list[tuple[str, str]]:
        """(who, URL) pairs to print: URLs that reach the server from elsewhere."""
        hosts = reachable_hosts(host)
        if not self.required:
            return [("open", f"http://{hosts[0]}:{port}/")]
        out = [("drivers (may take control)", f"http://{h}:{port}/?token={self.driver_token}")
               for h in hosts[:1]]
        out += [("viewers (watch only)", f"http://{h}:{port}/?token={self.viewer_token}")
                for h in hosts[:1]]
        if self.open_demo:
            out.append(("anyone may watch", f"http://{hosts[0]}:{port}/"))
        return out


def _bracket(addr: str) -> str:
    return f"[{addr}]" if ":" in addr and not addr.startswith("[") else addr


def reachable_hosts(host: str) -> list[str]:
    """Addresses that reach a server bound to ``host``: for a wildcard bind, this machine's
    network addresses (the one with the default route first), else ``host`` itself."""
    if host not in ("0.0.0.0", "", "::"):
        return [_bracket(host)]
    found: list[str] = []
    family = socket.AF_INET6 if host == "::" else socket.AF_INET
    probe = "2001:db8::1" if family == socket.AF_INET6 else "192.0.2.1"  # documentation nets
    with contextlib.suppress(OSError), socket.socket(family, socket.SOCK_DGRAM) as s:
        s.connect((probe, 9))  # UDP: picks the outgoing address, sends nothing
        found.append(s.getsockname()[0])
    with contextlib.suppress(OSError):
        for info in socket.getaddrinfo(socket.gethostname(), None, family):
            found.append(info[4][0])
    usable = []
    for a in found:
        with contextlib.suppress(ValueError):
            ip = ipaddress.ip_address(a.split("%")[0])
            if not (ip.is_loopback or ip.is_link_local or ip.is_unspecified) and a not in usable:
                usable.append(a)
    return [_bracket(a) for a in usable] or ["127.0.0.1" if family == socket.AF_INET else "[::1]"]


__all__ = ["Access", "AccessConfig", "AccessError", "DRIVER", "VIEWER", "is_loopback",
           "reachable_hosts", "route"]
