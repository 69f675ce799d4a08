"""A headless viser client: speaks viser's websocket protocol, without a browser.

The server sends frames of ``[8 B msgpack size][8 B zstd size][zstd(msgpack)][buffers]``;
the msgpack holds ``{"messages": [{"type": ..., ...}], ...}``. The client sends msgpack
messages; viser counts a connection as a client after its first ``ViewerCameraMessage``.
Used by the UI bench (frames of robot-pose updates per second) and the tests (what a late
client sees; :class:`ProbeClient`: a client that sends what a browser, or an attacker, would).

``python -m app.ui.wsclient URL --clients N --seconds S`` runs N clients and prints JSON.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import threading
import time
from dataclasses import dataclass, field

import msgspec
import viser
import websockets
import zstandard

POSE_TYPES = ("SetPositionMessage", "SetOrientationMessage")
ROBOT_NODES = ("/ego/base_link", "/follower/base_link", "/payload")


def decode_frame(raw: bytes) -> list[dict]:
    """The messages in one server frame (binary buffers left as placeholders)."""
    size = int.from_bytes(raw[0:8], "little")
    csize = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + csize], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def camera_message(width: int = 1280, height: int = 720) -> bytes:
    from viser._messages import ViewerCameraMessage

    msg = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(3.0, 3.0, 3.0),
                              fov=1.3, near=0.01, far=1000.0, image_height=height,
                              image_width=width, look_at=(0.0, 0.0, 0.0),
                              up_direction=(0.0, 0.0, 1.0))
    return msgspec.msgpack.encode(msg.as_serializable_dict())


@dataclass
class ClientStats:
    frames: int = 0
    pose_frames: int = 0  # frames that moved a robot or the payload
    messages: int = 0
    bytes: int = 0
    first_pose_t: float | None = None
    last_pose_t: float | None = None
    types: dict = field(default_factory=dict)
    positions: dict = field(default_factory=dict)  # node name -> last position
    names: set = field(default_factory=set)  # nodes created

    def rate(self, t0: float, t1: float) -> float:
        return self.pose_frames / (t1 - t0) if t1 > t0 else 0.0


async def run_client(url: str, stats: ClientStats, stop: asyncio.Event,
                     count_from: list[float]) -> None:
    proto = f"viser-v{viser.__version__}"
    async with websockets.connect(url, subprotocols=[proto], max_size=None,
                                  compression=None) as ws:
        await ws.send(camera_message())
        while not stop.is_set():
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=0.2)
            except TimeoutError:
                continue
            now = time.perf_counter()
            msgs = decode_frame(raw)
            counting = now >= count_from[0]
            pose = False
            for m in msgs:
                t = m.get("type", "?")
                name = m.get("name")
                if t in POSE_TYPES and name in ROBOT_NODES:
                    pose = True
                    if t == "SetPositionMessage":
                        stats.positions[name] = tuple(m["position"])
                elif t.endswith("Message") and "props" in m and name:
                    stats.names.add(name)
                    pos = m.get("props", {}).get("position")
                    if name in ROBOT_NODES and pos is not None:
                        stats.positions[name] = tuple(pos)
                if counting:
                    stats.types[t] = stats.types.get(t, 0) + 1
            if counting:
                stats.frames += 1
                stats.messages += len(msgs)
                stats.bytes += len(raw)
                if pose:
                    stats.pose_frames += 1
                    stats.first_pose_t = stats.first_pose_t or now
                    stats.last_pose_t = now


class BackgroundClients:
    """N headless clients on an asyncio loop in a thread."""

    def __init__(self, url: str, n: int = 1):
        self.url = url
        self.stats = [ClientStats() for _ in range(n)]
        self.count_from = [0.0]
        self._loop = asyncio.new_event_loop()
        self._stop: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._run, daemon=True, name="ws-clients")
        self.errors: list[str] = []

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._stop = asyncio.Event()

        async def main():
            tasks = [run_client(self.url, s, self._stop, self.count_from) for s in self.stats]
            results = await asyncio.gather(*tasks, return_exceptions=True)
            self.errors = [repr(r) for r in results if isinstance(r, Exception)]

        self._loop.run_until_complete(main())

    def start(self) -> BackgroundClients:
        self._thread.start()
        return self

    def start_counting(self) -> None:
        for s in self.stats:
            s.frames = s.pose_frames = s.messages = s.bytes = 0
            s.types = {}
        self.count_from[0] = time.perf_counter()

    def stop(self) -> None:
        if self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(5.0)


class ProbeClient:
    """One headless client with a synchronous API, for tests that act like a browser (or
    like someone sending what no browser would): it keeps the GUI the server built for it
    (widgets by label, Markdown text, notifications) and sends viser messages.

    ``ProbeClient(url)`` connects (``url`` may carry ``?token=...``); ``refused`` is the
    HTTP status when the handshake was refused. Messages are plain dicts, as the browser
    sends them: ``{"type": "GuiUpdateMessage", "uuid": ..., "updates": {...}}``.
    """

    def __init__(self, url: str, timeout: float = 10.0, headers: dict | None = None):
        self.url = url
        self.widgets: dict[str, dict] = {}  # uuid -> {"type", "props"}
        self.notifications: list[dict] = []
        self.downloads: list[dict] = []  # FileTransferStartDownload messages (no content)
        self.refused: int | None = None
        self.closed = threading.Event()
        self.connected = threading.Event()
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._ws = None
        self._headers = headers
        self._thread = threading.Thread(target=self._run, daemon=True, name="probe-client")
        self._thread.start()
        t0 = time.monotonic()
        while not (self.connected.is_set() or self.closed.is_set()):
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"no answer from {url}")
            time.sleep(0.01)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._main())

    async def _main(self) -> None:
        proto = f"viser-v{viser.__version__}"
        try:
            async with websockets.connect(self.url, subprotocols=[proto], max_size=None,
                                          compression=None, additional_headers=self._headers
                                          ) as ws:
                self._ws = ws
                await ws.send(camera_message())
                self.connected.set()
                async for raw in ws:
                    self._take(decode_frame(raw))
        except websockets.InvalidStatus as exc:
            self.refused = exc.response.status_code
        except (OSError, websockets.ConnectionClosed):
            pass
        finally:
            self.closed.set()

    def _take(self, msgs: list[dict]) -> None:
        with self._lock:
            for m in msgs:
                t = m.get("type", "")
                if t == "NotificationShowMessage":
                    self.notifications.append(dict(m.get("props") or m))
                elif t == "FileTransferStartDownload":
                    self.downloads.append(dict(m))
                elif t == "GuiUpdateMessage" and m.get("uuid") in self.widgets:
                    self.widgets[m["uuid"]]["props"].update(m.get("updates") or {})
                elif t.startswith("Gui") and "uuid" in m and isinstance(m.get("props"), dict):
                    self.widgets[m["uuid"]] = {"type": t, "props": dict(m["props"])}
                elif t == "GuiRemoveMessage":
                    self.widgets.pop(m.get("uuid"), None)

    # -------------------------------------------------------------- what it sees
    def find(self, label: str, kind: str | None = None) -> str:
        """The uuid of the widget labelled ``label`` (``kind``: e.g. "GuiSliderMessage")."""
        with self._lock:
            for uuid, w in self.widgets.items():
                if w["props"].get("label") == label and (kind is None or w["type"] == kind):
                    return uuid
        raise KeyError(f"no widget {label!r}")

    def has(self, label: str, kind: str | None = None) -> bool:
        """Whether a widget labelled ``label`` has arrived (a GUI comes in many messages)."""
        try:
            self.find(label, kind)
        except KeyError:
            return False
        return True

    def texts(self) -> list[str]:
        """The content of every Markdown widget."""
        with self._lock:
            return [str(w["props"].get("_markdown", "")) for w in self.widgets.values()
                    if w["type"] == "GuiMarkdownMessage"]

    # -------------------------------------------------------------- what it sends
    def send(self, message: dict) -> None:
        data = msgspec.msgpack.encode(message)
        fut = asyncio.run_coroutine_threadsafe(self._ws.send(data), self._loop)
        fut.result(10.0)

    def set_value(self, label: str, value, kind: str | None = None) -> None:
        self.send({"type": "GuiUpdateMessage", "uuid": self.find(label, kind),
                   "updates": {"value": value}})

    def click(self, label: str, value=True) -> None:
        """A button (``value`` True) or a button group's option (``value`` its text)."""
        kind = "GuiButtonMessage" if value is True else "GuiButtonGroupMessage"
        self.set_value(label, value, kind)

    def drag(self, node: str, phase: str, start, end, modifier: str | None = None) -> None:
        """A left-button drag on scene node ``node``, as a browser sends it (``phase``:
        start, update or end; ``start``: the grabbed point, ``end``: the pointer, both in
        world coordinates)."""
        self.send({"type": "SceneNodeDragMessage", "phase": phase, "name": node,
                   "instance_index": None, "start_position": [float(v) for v in start],
                   "start_screen_pos": [0.0, 0.0], "end_position": [float(v) for v in end],
                   "end_screen_pos": [0.0, 0.0], "button": "left", "modifier": modifier,
                   "owner": ""})

    def upload(self, label: str, name: str, parts: list[bytes], declared: int | None = None,
               transfer: str = "t1") -> None:
        """Stream an upload to the upload button ``label``, part by part (``declared``:
        the size it claims, the real total by default)."""
        uuid = self.find(label, "GuiUploadButtonMessage")
        total = sum(len(p) for p in parts) if declared is None else declared
        self.send({"type": "FileTransferStartUpload", "source_component_uuid": uuid,
                   "transfer_uuid": transfer, "filename": name, "mime_type": "text/csv",
                   "part_count": len(parts), "size_bytes": total})
        for i, part in enumerate(parts):
            if self.closed.is_set():
                return
            self.send({"type": "FileTransferPart", "source_component_uuid": uuid,
                       "transfer_uuid": transfer, "part_index": i, "content": part})

    def close(self) -> None:
        if self._ws is not None and not self.closed.is_set():
            asyncio.run_coroutine_threadsafe(self._ws.close(), self._loop)
        self.closed.wait(5.0)
        self._thread.join(5.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.ui.wsclient")
    p.add_argument("url")
    p.add_argument("--clients", type=int, default=1)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--warmup", type=float, default=2.0)
    args = p.parse_args(argv)
    clients = BackgroundClients(args.url, args.clients).start()
    time.sleep(args.warmup)
    clients.start_counting()
    t0 = time.perf_counter()
    time.sleep(args.seconds)
    t1 = time.perf_counter()
    rates = [s.rate(t0, t1) for s in clients.stats]
    clients.stop()
    print(json.dumps({"rates": rates, "frames": [s.frames for s in clients.stats],
                      "bytes": [s.bytes for s in clients.stats], "errors": clients.errors,
                      "seconds": t1 - t0}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
