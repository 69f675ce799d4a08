"""The multi-client control lock: everyone watches the same world, one client drives.

The first client to connect gets control; any client can take it ("Take control"); a
client that leaves releases it, and it passes to the longest-connected remaining client.
Every action checks :meth:`ControlLock.check` on the server, whatever the browser shows.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class NotInControl(PermissionError):
    """An action from a client that does not hold the control lock."""


class ControlLock:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._owner: int | None = None
        self._clients: list[int] = []  # in connection order
        self._listeners: list[Callable[[int | None], None]] = []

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

    def _notify(self, before: int | None) -> None:
        if self._owner != before:
            for fn in list(self._listeners):
                fn(self._owner)

    def connect(self, client_id: int) -> bool:
        """Register a client; it gets control if nobody has it. Returns whether it has."""
        with self._lock:
            before = self._owner
            if client_id not in self._clients:
                self._clients.append(client_id)
            if self._owner is None:
                self._owner = client_id
        self._notify(before)
        return self._owner == client_id

    def disconnect(self, client_id: int) -> None:
        with self._lock:
            before = self._owner
            if client_id in self._clients:
                self._clients.remove(client_id)
            if self._owner == client_id:
                self._owner = self._clients[0] if self._clients else None
        self._notify(before)

    def take(self, client_id: int) -> None:
        with self._lock:
            if client_id not in self._clients:
                raise NotInControl(f"client {client_id} is not connected")
            before = self._owner
            self._owner = client_id
        self._notify(before)

    def is_owner(self, client_id: int | None) -> bool:
        return client_id is not None and client_id == self._owner

    def check(self, client_id: int | None) -> None:
        if not self.is_owner(client_id):
            raise NotInControl("another client has control: press Take control first")
