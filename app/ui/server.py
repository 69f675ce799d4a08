"""``python -m app serve``: the web app on http://127.0.0.1:8080.

:class:`App` wires the parts: a viser server, the physics :class:`SimRunner`, the shared
:class:`SceneView`, one :class:`ClientPanel` per browser, the :class:`ControlLock` and the
UI thread that syncs the scene (up to 50 Hz) and the panels from the runner's snapshots.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path as FsPath

import viser

from app.paths import Path, PathError
from app.ui.actions import Actions
from app.ui.clients import ControlLock, NotInControl
from app.ui.drawing import PathDrawer
from app.ui.panels import HANDLE_RANGE, ClientPanel
from app.ui.runner import SimRunner
from app.ui.scene import SceneView

ROOT = FsPath(__file__).resolve().parents[2]


def _default(rel: str) -> str:
    """``rel`` from the working directory if it is there, else from the repository."""
    return rel if FsPath(rel).exists() else str(ROOT / rel)


DEFAULT_PATH = "paths/gradual_sine.csv"
DEFAULT_POLICY = "policies/policy.pt"
UI_RATE = 50.0  # Hz, scene sync
HISTORY_PERIOD = 0.2  # s


class App:
    def __init__(self, path: Path, *, host: str = "127.0.0.1", port: int = 8080,
                 policy_file: str | None = DEFAULT_POLICY, paths_dir: str = "paths",
                 verbose: bool = True, load_policy_async: bool = True, seed: int = 0,
                 sessions_dir: str | None = None,
                 clock: Callable[[], float] = time.perf_counter):
        # ``clock`` paces the physics and the teleop timeout (tests pass one they advance).
        self.runner = SimRunner(path, policy_file=policy_file, seed=seed,
                                load_policy_async=load_policy_async, clock=clock)
        # Every run is recorded (any mode) into sessions_dir; None records nothing.
        self.sessions_dir = FsPath(sessions_dir) if sessions_dir else None
        self.recorder = None
        if self.sessions_dir is not None:
            self.sessions_dir.mkdir(parents=True, exist_ok=True)
            self.new_recording()
        self.verbose = verbose
        with self._quiet():
            self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self.lock = ControlLock()
        self.drawer = PathDrawer()
        self.actions = Actions(self.runner, self.lock, self.drawer, paths_dir)
        self.scene = SceneView(self.server, self.drawer, self.runner.world.model)
        self.scene.on_payload_created = self._attach_push
        self.panels: dict[int, ClientPanel] = {}
        self._panels_lock = threading.Lock()
        self._click_cbs: dict[int, object] = {}
        self._stop = threading.Event()
        self._ui_thread: threading.Thread | None = None
        self._scene_lock = threading.Lock()
        self._live_scene = True
        self.ui_errors: list[str] = []
        self._attach_drive_handle()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self.scene.sync(self.runner.snapshot, self.runner.trail())
        self._initial_camera()

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}"

    def start(self) -> App:
        self.runner.start()
        self._ui_thread = threading.Thread(target=self._ui_loop, name="ui-sync", daemon=True)
        self._ui_thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._ui_thread is not None:
            self._ui_thread.join(5.0)
        self.runner.stop()
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        with self._quiet():
            self.server.stop()

    def _quiet(self):
        """viser prints a banner and "Server stopped" to stdout whatever ``verbose`` says;
        without ``verbose`` they go nowhere (``bench --json`` prints one JSON object)."""
        return (contextlib.nullcontext() if self.verbose
                else contextlib.redirect_stdout(io.StringIO()))

    def _initial_camera(self) -> None:
        """New browsers look along the path from behind the pair (the panels cover the
        right of the canvas, so the path runs a little left of the centre)."""
        x, y, yaw = self.runner.snapshot.path.start_pose()
        c, s = math.cos(yaw), math.sin(yaw)
        cam = self.server.initial_camera
        cam.position = (x - 3.0 * c + 1.6 * s, y - 3.0 * s - 1.6 * c, 1.8)
        cam.look_at = (x + 1.5 * c - 0.4 * s, y + 1.5 * s + 0.4 * c, 0.2)

    # ------------------------------------------------------------------ clients
    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.lock.connect(client.client_id)
        panel = ClientPanel(client, self.actions, self)
        with self._panels_lock:
            self.panels[client.client_id] = panel
        panel.sync(self.runner.snapshot, force=True, history=self.runner.history())

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._panels_lock:
            panel = self.panels.pop(client.client_id, None)
            self._click_cbs.pop(client.client_id, None)
        if panel is not None:
            panel.close()
        self.actions.client_left(client.client_id)

    def enable_clicks(self, cid: int, on: bool) -> None:
        """Scene clicks from client ``cid`` go to its panel (drawing, bump placement)."""
        with self._panels_lock:
            panel = self.panels.get(cid)
            registered = self._click_cbs.get(cid)
        if panel is None:
            return
        if on and registered is None:
            cb = panel.client.scene.on_click()(panel.on_click)
            with self._panels_lock:
                self._click_cbs[cid] = cb
        elif not on and registered is not None:
            panel.client.scene.remove_click_callback(registered)
            with self._panels_lock:
                self._click_cbs.pop(cid, None)

    # ------------------------------------------------------------------ recording
    def new_recording(self) -> FsPath:
        """Close the current session file (it can then be downloaded) and start a new one.
        Runs on the physics thread, between steps."""
        from app.session.recorder import Recorder

        def do(r: SimRunner) -> FsPath:
            if self.recorder is not None:
                self.recorder.close()
            stamp = time.strftime("%Y%m%d-%H%M%S")
            file = self.sessions_dir / f"app-{stamp}.session.jsonl"
            n = 1
            while file.exists():
                n += 1
                file = self.sessions_dir / f"app-{stamp}-{n}.session.jsonl"
            self.recorder = Recorder(file, source="app")
            self.recorder.attach(r.episode)
            return file

        return self.runner.call(do)

    # ------------------------------------------------------------------ other sources
    def pause_live_scene(self) -> None:
        """Stop drawing the live simulation (e.g. while a recorded session is replayed);
        the physics and the panels carry on."""
        self._live_scene = False

    def resume_live_scene(self) -> None:
        with self._scene_lock:
            self.scene.force_resend()
        self._live_scene = True

    def show_snapshot(self, snap) -> None:
        """Draw ``snap`` (a :class:`~app.ui.runner.Snapshot`, e.g. a replayed frame)."""
        with self._scene_lock:
            self.scene.sync(snap)

    # ------------------------------------------------------------------ drags
    def _attach_drive_handle(self) -> None:
        @self.scene.handle.on_drag("left")
        async def _(event) -> None:  # async: phases arrive in order on the event loop
            self.on_handle_drag(event)

    def on_handle_drag(self, event) -> None:
        """Dragging the ball above the ego is a joystick in the ego's frame: forward/back
        drives, left/right turns; the drive holds until the drag ends."""
        cid = event.client_id
        try:
            if event.phase == "end":
                self.actions.release(cid)
                return
            yaw = self.runner.snapshot.planar[0][2]
            dx = event.end_position[0] - event.start_position[0]
            dy = event.end_position[1] - event.start_position[1]
            fwd = (dx * math.cos(yaw) + dy * math.sin(yaw)) / HANDLE_RANGE
            turn = (-dx * math.sin(yaw) + dy * math.cos(yaw)) / HANDLE_RANGE
            self.actions.drive(cid, max(-1.0, min(1.0, fwd)), max(-1.0, min(1.0, turn)),
                               hold=True)
            snap = self.runner.snapshot
            if not snap.running and not snap.dropped:
                self.runner.play()
        except (NotInControl, ValueError):
            pass

    def _attach_push(self, box) -> None:
        @box.on_drag("left")
        async def _(event) -> None:
            self.on_payload_drag(event)

    def on_payload_drag(self, event) -> None:
        """Dragging the payload pulls it with a spring (mjviser-style push by hand)."""
        cid = event.client_id
        try:
            if event.phase == "start":
                self.actions.push_start(cid, "payload", event.start_position)
            elif event.phase == "update":
                self.actions.push_move(cid, event.end_position)
            else:
                self.actions.push_end(cid)
        except (NotInControl, ValueError):
            pass

    # ------------------------------------------------------------------ UI thread
    def _ui_loop(self) -> None:
        period = 1.0 / UI_RATE
        next_t = time.perf_counter()
        hist_t = 0.0
        while not self._stop.is_set():
            now = time.perf_counter()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            next_t = max(next_t + period, now - period)
            try:
                snap = self.runner.snapshot
                if self._live_scene:
                    with self._scene_lock:
                        self.scene.sync(snap, self.runner.trail())
                history = None
                if now - hist_t >= HISTORY_PERIOD:
                    hist_t = now
                    history = self.runner.history()
                with self._panels_lock:
                    panels = list(self.panels.items())
                live = self.server.get_clients()  # a leaving client is dropped here first
                for cid, panel in panels:
                    if cid in live:
                        panel.sync(snap, history=history)
            except Exception as exc:  # keep the app alive; remember what went wrong
                msg = f"{type(exc).__name__}: {exc}"
                if len(self.ui_errors) < 100:
                    self.ui_errors.append(msg)


def _parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str):  # one line, exit status 2
            raise SystemExit(_fail(message))

    p = Parser(prog="python -m app serve", description="the browser app")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, loopback only)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--policy", default=_default(DEFAULT_POLICY),
                   help=f"TorchScript policy file (default {DEFAULT_POLICY})")
    p.add_argument("--path", default=_default(DEFAULT_PATH),
                   help=f"path CSV file, header x,y (default {DEFAULT_PATH})")
    p.add_argument("--paths-dir", default=_default("paths"),
                   help="where the path list and Save live (default paths/)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sessions-dir", default="sessions",
                   help="where every run is recorded (default sessions/)")
    p.add_argument("--no-record", action="store_true", help="do not record sessions")
    return p


def _fail(message: str) -> int:
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if not (0 <= args.port <= 65535):
        return _fail(f"--port: must be 0..65535, got {args.port}")
    try:
        path = Path.from_file(args.path)
    except PathError as exc:
        return _fail(str(exc))
    if not FsPath(args.paths_dir).is_dir():
        return _fail(f"--paths-dir: {args.paths_dir} is not a directory")
    sys.setswitchinterval(0.001)  # the physics thread gets the GIL back quickly
    try:
        app = App(path, host=args.host, port=args.port, policy_file=args.policy,
                  paths_dir=args.paths_dir, seed=args.seed,
                  sessions_dir=None if args.no_record else args.sessions_dir).start()
    except OSError as exc:
        return _fail(f"cannot serve on {args.host}:{args.port} ({exc})")
    print(f"Diablo pair: open {app.url} (Ctrl+C to quit)", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
