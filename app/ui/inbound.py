"""Messages from browsers, checked before viser acts on them.

viser hands every client message to the server-wide handlers first and then to the
client's own (where the per-client panels live), in that order, on its event loop. The
handlers registered here run in the first group, so they see each message before the panels'
widgets do:

- ``GuiUpdateMessage``: a browser only ever sends ``{"value": ...}``; viser would apply any
  property it is sent (``options``, ``disabled``, even its callback lists). Everything but
  ``value`` is dropped.
- File uploads arrive as a start message and 512 KB parts that viser buffers until the
  last one. :class:`InboundGuard` counts them as they stream: an upload from a client that
  may not upload, one that declares more than the limit, one that sends more than it
  declared or the limit, or a third one in flight from the same client, is dropped (viser's
  buffer for it is discarded and later parts are ignored) and the client is told why.
"""

from __future__ import annotations

import asyncio
import collections
import threading
from collections.abc import Callable

from viser import _messages as vm

from app.limits import MAX_UPLOADS_IN_FLIGHT, UPLOAD_MAX_BYTES

ALLOWED_GUI_PROPS = frozenset({"value"})


class InboundGuard:
    def __init__(self, server, *, may_upload: Callable[[int], bool],
                 tell: Callable[[int, str], None], limit: int = UPLOAD_MAX_BYTES,
                 max_in_flight: int = MAX_UPLOADS_IN_FLIGHT):
        ws = getattr(server, "_websock_server", None)
        if ws is None or not hasattr(ws, "register_handler"):
            raise RuntimeError("viser changed: cannot check client messages (no server-wide "
                               "message handlers); refusing to serve")
        self.server = server
        self.may_upload = may_upload
        self.tell = tell
        self.limit = int(limit)
        self.max_in_flight = int(max_in_flight)
        self._lock = threading.Lock()
        self._flight: dict[str, list] = {}  # transfer uuid -> [client, declared, bytes, parts]
        self._refused: collections.OrderedDict[str, int] = collections.OrderedDict()
        self.dropped_uploads = 0
        self.dropped_props = 0
        ws.register_handler(vm.GuiUpdateMessage, self._gui_update)
        ws.register_handler(vm.FileTransferStartUpload, self._upload_start)
        ws.register_handler(vm.FileTransferPart, self._upload_part)
        ws.on_client_disconnect(self._client_left)

    # ------------------------------------------------------------------ GUI updates
    def _gui_update(self, client_id: int, message) -> None:
        updates = message.updates if isinstance(message.updates, dict) else {}
        extra = set(updates) - ALLOWED_GUI_PROPS
        if extra or not isinstance(message.updates, dict):
            self.dropped_props += len(extra) or 1
            message.updates = {k: v for k, v in updates.items() if k in ALLOWED_GUI_PROPS}

    # ------------------------------------------------------------------ uploads
    def _upload_start(self, client_id: int, message) -> None:
        uuid = str(message.transfer_uuid)
        declared, parts = message.size_bytes, message.part_count
        with self._lock:
            mine = sum(1 for f in self._flight.values() if f[0] == client_id)
        if not self.may_upload(client_id):
            why = "watching only: press Take control before uploading"
        elif not isinstance(declared, int) or not isinstance(parts, int) or declared < 0 \
                or parts < 0:
            why = "upload refused: bad size"
        elif declared > self.limit:
            why = f"file is too large ({declared} bytes, limit {self.limit})"
        elif mine >= self.max_in_flight:
            why = "upload refused: another upload is still in progress"
        else:
            if parts > 0:  # viser finishes a zero-part upload at once
                with self._lock:
                    self._flight[uuid] = [client_id, declared, 0, 0, parts]
            return
        self._refuse(client_id, uuid, why)
        # viser's own handler for this message runs after this one and starts a buffer:
        # drop it as soon as that has happened.
        asyncio.get_running_loop().call_soon(self._discard, client_id, uuid)

    def _upload_part(self, client_id: int, message) -> None:
        uuid = str(message.transfer_uuid)
        with self._lock:
            f = self._flight.get(uuid)
            refused = uuid in self._refused
        if refused or f is None or f[0] != client_id:
            self._discard(client_id, uuid)  # viser ignores parts of unknown transfers
            return
        content = message.content
        size = len(content) if isinstance(content, bytes | bytearray) else self.limit + 1
        with self._lock:
            f[2] += size
            f[3] += 1
            got, declared, n, parts = f[2], f[1], f[3], f[4]
        if got > self.limit or got > declared:
            self._refuse(client_id, uuid, f"file is too large (more than "
                                          f"{min(self.limit, declared)} bytes)")
            self._discard(client_id, uuid)
        elif n >= parts:
            with self._lock:
                self._flight.pop(uuid, None)  # complete: viser hands it to the panel

    def _refuse(self, client_id: int, uuid: str, why: str) -> None:
        with self._lock:
            self._flight.pop(uuid, None)
            self._refused[uuid] = client_id
            while len(self._refused) > 256:
                self._refused.popitem(last=False)
            self.dropped_uploads += 1
        try:
            self.tell(client_id, why)
        except Exception:  # the client may be gone
            pass

    def _discard(self, client_id: int, uuid: str) -> None:
        """Drop viser's buffer of a transfer (the client's GUI and the server-wide one)."""
        apis = [getattr(self.server, "gui", None)]
        client = self.server.get_clients().get(client_id)
        if client is not None:
            apis.append(client.gui)
        for api in apis:
            states = getattr(api, "_current_file_upload_states", None)
            if isinstance(states, dict):
                states.pop(uuid, None)

    def _client_left(self, conn) -> None:
        with self._lock:
            for uuid in [u for u, f in self._flight.items() if f[0] == conn.client_id]:
                self._flight.pop(uuid, None)


__all__ = ["ALLOWED_GUI_PROPS", "InboundGuard"]
