"""The multi-client control lock: everyone watches the same world, one client drives.

The first client allowed to drive gets control; any such client can take it ("Take
control"); a client that leaves releases it, and it passes to the longest-connected
remaining client that may drive. Clients connected with a viewer link never get it. Every
action checks :meth:`ControlLock.check` on the server, whatever the browser shows.

Browser tabs are known by viser's client ids (0, 1, ...); teleop pages
(:mod:`app.ui.teleop_link`) by negative ids (-1, -2, ...), which viser never uses.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


def client_label(client_id: int | None) -> str:
    """How people see a client: "client 3" (a browser tab) or "teleop page 1"."""
    if client_id is None:
        return "nobody"
    return f"teleop page {-client_id}" if client_id < 0 else f"client {client_id}"


class NotInControl(PermissionError):
    """An action from a client that does not hold the control lock."""


class ControlLock:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._owner: int | None = None
        self._clients: list[int] = []  # in connection order
        self._drivers: set[int] = set()  # the clients that may take control
        self._listeners: list[Callable[[int | None], None]] = []
        self._handover: list[Callable[[int | None, int | None], None]] = []

    @property
    def owner(self) -> int | None:
        return self._owner

    @property
    def clients(self) -> list[int]:
        with self._lock:
            return list(self._clients)

    def on_change(self, fn: Callable[[int | None], None]) -> None:
        """``fn(owner)`` after every change of owner (called outside the lock)."""
        self._listeners.append(fn)

    def on_handover(self, fn: Callable[[int | None, int | None], None]) -> None:
        """``fn(new_owner, old_owner)`` after every change of owner, before the
        :meth:`on_change` listeners (the old owner's drive, spring... end there)."""
        self._handover.append(fn)

    def _notify(self, before: int | None) -> None:
        after = self._owner
        if after != before:
            for fn in list(self._handover):
                fn(after, before)
            for fn in list(self._listeners):
                fn(after)

    def may_drive(self, client_id: int | None) -> bool:
        return client_id in self._drivers

    def connect(self, client_id: int, may_drive: bool = True) -> bool:
        """Register a client; one that may drive gets control if nobody has it. Returns
        whether it has control."""
        with self._lock:
            before = self._owner
            if client_id not in self._clients:
                self._clients.append(client_id)
            if may_drive:
                self._drivers.add(client_id)
            if self._owner is None and may_drive:
                self._owner = client_id
        self._notify(before)
        return self._owner == client_id

    def disconnect(self, client_id: int) -> None:
        with self._lock:
            before = self._owner
            if client_id in self._clients:
                self._clients.remove(client_id)
            self._drivers.discard(client_id)
            if self._owner == client_id:
                self._owner = next((c for c in self._clients if c in self._drivers), None)
        self._notify(before)

    def take(self, client_id: int) -> None:
        with self._lock:
            if client_id not in self._clients:
                raise NotInControl(f"client {client_id} is not connected")
            if client_id not in self._drivers:
                raise NotInControl("this link is for watching only: a driver link is needed "
                                   "to take control")
            before = self._owner
            self._owner = client_id
        self._notify(before)

    def is_owner(self, client_id: int | None) -> bool:
        return client_id is not None and client_id == self._owner

    def check(self, client_id: int | None) -> None:
        if not self.is_owner(client_id):
            raise NotInControl("another client has control: press Take control first")
