"""``python -m app serve``: the web app on http://127.0.0.1:8080.

:class:`App` wires the parts: a viser server behind the access gate (:mod:`app.ui.access`)
and the message checks (:mod:`app.ui.inbound`), the physics :class:`SimRunner`, the shared
:class:`SceneView`, one :class:`ClientPanel` per browser, the :class:`ControlLock` with the
hand-over of what a driver holds (:mod:`app.ui.handover`), and the UI thread that syncs the
scene (up to 50 Hz) and the panels from the runner's snapshots.
"""

from __future__ import annotations

import contextlib
import errno
import io
import math
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import viser

from app.paths import TrackedPath
from app.ui.access import DRIVER, VIEWER, Access, AccessConfig
from app.ui.actions import Actions
from app.ui.camera import start_view
from app.ui.clients import ControlLock, NotInControl
from app.ui.demo import DemoLoop, PathCycle
from app.ui.drawing import PathDrawer
from app.ui.grab import Grabs
from app.ui.handover import Holdings, inherited
from app.ui.inbound import InboundGuard
from app.ui.names import ClientNames
from app.ui.panels import HANDLE_RANGE, ClientPanel
from app.ui.replay_view import ReplayView
from app.ui.runner import SimRunner
from app.ui.scene import SceneView
from app.ui.teleop_link import TeleopLink

ROOT = Path(__file__).resolve().parents[2]


def _default(rel: str) -> str:
    """``rel`` from the working directory if it is there, else from the repository."""
    return rel if Path(rel).exists() else str(ROOT / rel)


DEFAULT_PATH = "paths/gradual_sine.csv"
# The app's default: our own layout, which completes every Table I path without a drop;
# the paper layout (policies/policy.pt, for the paper's node) is one --policy away.
DEFAULT_POLICY = "policies/preview/policy.pt"
UI_RATE = 50.0  # Hz, scene sync
HISTORY_PERIOD = 0.2  # s


def check_port_free(host: str, port: int) -> None:
    """Refuse a busy ``port`` (viser would silently move to the next free one)."""
    if port == 0:
        return
    try:
        with socket.create_server((host or "0.0.0.0", port)):
            pass
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise OSError(errno.EADDRINUSE, f"port {port} is in use (choose another with "
                                            f"--port)") from None
        raise


class App:
    def __init__(self, path: TrackedPath, *, host: str = "127.0.0.1", port: int = 8080,
                 policy_file: str | None = DEFAULT_POLICY, paths_dir: str = "paths",
                 verbose: bool = True, load_policy_async: bool = True, seed: int = 0,
                 sessions_dir: str | None = None, access: AccessConfig | None = None,
                 clock: Callable[[], float] = time.perf_counter, kiosk: bool = False):
        # ``clock`` paces the physics and the teleop timeout (tests pass one they advance);
        # ``kiosk``: every new screen starts in the kiosk view (``--demo``).
        self.access = Access(access or AccessConfig(host=host))
        check_port_free(host, port)
        self.runner = SimRunner(path, policy_file=policy_file, seed=seed,
                                load_policy_async=load_policy_async, clock=clock)
        self.replay_view = ReplayView()  # the banner and read-outs of a replay
        # Every run is recorded (any mode) into sessions_dir; None records nothing.
        self.sessions_dir = Path(sessions_dir) if sessions_dir else None
        self.recorder = None
        if self.sessions_dir is not None:
            self.sessions_dir.mkdir(parents=True, exist_ok=True)
            self.new_recording()
        self.verbose = verbose
        self.server = self._serve(host, port, verbose)
        self.lock = ControlLock()
        self.drawer = PathDrawer()
        self.actions = Actions(self.runner, self.lock, self.drawer, paths_dir)
        self.names = ClientNames()
        self.kiosk_default = kiosk
        self.demo = DemoLoop(self.runner, PathCycle(paths_dir, self.actions.list_paths))
        self.actions.demo = self.demo
        self.holdings = Holdings(self.runner, is_live=lambda c: c in self.server.get_clients(),
                                 is_owner=self.lock.is_owner)
        self.lock.on_handover(self._handover)
        self.inbound = InboundGuard(self.server, may_upload=self.lock.is_owner,
                                    tell=self._tell)
        self.teleop_link = TeleopLink(self.actions, name_of=self.names.name).install(
            self.access)  # the /teleop page
        self.scene = SceneView(self.server, self.drawer, self.runner.world.model)
        self.grabs = Grabs(self.actions, self.holdings, tell=self._tell)
        self.scene.on_body_created = self.grabs.attach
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

    def _serve(self, host: str, port: int, verbose: bool) -> viser.ViserServer:
        # viser's banner shows links without the token: not printed when tokens are on
        with self._quiet(banner=not self.access.required), self.access.serving():
            server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server = server
        try:
            self._check_server(port)
        except Exception:
            self.runner.stop()
            if self.recorder is not None:
                self.recorder.close()
            with self._quiet():
                server.stop()
            raise
        server.gui.configure_theme(control_width="large", show_share_button=False)
        # Docked, the controls take their width from the canvas instead of covering its
        # right-hand side: a view centred on the pair frames it in what people can see.
        server.gui.main_panel.dock_right()
        return server

    def _check_server(self, port: int) -> None:
        if not self.access.installed:
            raise RuntimeError("viser changed: the access gate could not be installed")
        if port and self.server.get_port() != port:
            raise OSError(errno.EADDRINUSE, f"port {port} is in use (choose another with "
                                            f"--port)")
        self.access.attach(self.server._websock_server)

    @property
    def url(self) -> str:
        """A URL that reaches the app (with the driver token when tokens are on)."""
        if not self.access.required:
            host = self.server.get_host()
            return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}"
        return self.links()[0][1]

    def links(self) -> list[tuple[str, str]]:
        """(who, URL) for each kind of link to hand out."""
        return self.access.links(self.server.get_host(), self.port)

    def ws_url(self, token: str | None = None) -> str:
        """The websocket URL a headless client uses (``token``: a driver or viewer token)."""
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"ws://{host}:{self.port}/" + (f"?token={token}" if token else "")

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

    def _quiet(self, banner: bool = True):
        """viser prints a banner and "Server stopped" to stdout whatever ``verbose`` says;
        without ``verbose`` (or ``banner``) they go nowhere (``bench --json`` prints one
        JSON object)."""
        return (contextlib.nullcontext() if self.verbose and banner
                else contextlib.redirect_stdout(io.StringIO()))

    def _initial_camera(self) -> None:
        """New browsers look along the path from behind the pair, the pair in the middle
        of the canvas (see :mod:`app.ui.camera`)."""
        position, look_at = start_view(self.runner.snapshot.path.start_pose())
        cam = self.server.initial_camera
        cam.position = position
        cam.look_at = look_at

    # ------------------------------------------------------------------ clients
    def role(self, cid: int) -> str:
        """``driver`` or ``viewer`` (every client is a driver without tokens)."""
        if not self.access.required:
            return DRIVER
        return self.access.role(cid) or VIEWER  # connected, so it passed the gate

    def _on_connect(self, client: viser.ClientHandle) -> None:
        role = self.role(client.client_id)
        self.names.assign(client.client_id)
        # The lock knows the client before its panel is sent: the browser shows each widget
        # as it arrives, and a Take control clicked before the panel is complete must work
        # (it was refused as "not connected" on a busy machine). The panel's first sync
        # reads who has control.
        self.lock.connect(client.client_id, may_drive=role == DRIVER)
        panel = ClientPanel(client, self.actions, self, role=role)
        with self._panels_lock:
            self.panels[client.client_id] = panel
        panel.sync(self.runner.snapshot, force=True, history=self.runner.history())

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        cid = client.client_id
        with self._panels_lock:
            panel = self.panels.pop(cid, None)
            self._click_cbs.pop(cid, None)
        if panel is not None:
            panel.mark_gone()
        self.actions.client_left(cid)  # its hand-over ends what it held
        if panel is not None:
            panel.close()
        self.access.forget(cid)
        self.names.forget(cid)

    def _tell(self, cid: int, text: str) -> None:
        with self._panels_lock:
            panel = self.panels.get(cid)
        if panel is not None:
            panel.notify("Not done", text)

    def _handover(self, new: int | None, old: int | None) -> None:
        """Control moved from ``old`` to ``new``: end what ``old`` held, tell ``new`` what
        it takes over."""
        ended = self.holdings.release(old) if old is not None else []
        if old is not None:
            self.actions.drop_drafts(old)
            self.enable_clicks(old, False)
        with self._panels_lock:
            new_panel = self.panels.get(new) if new is not None else None
            old_panel = self.panels.get(old) if old is not None else None
        if old_panel is not None and new is not None:
            old_panel.notify("Control taken", f"{self.names.name(new)} has control now"
                             + (f"; ended {', '.join(ended)}" if ended else ""),
                             color="yellow")
        if new_panel is not None and old is not None:
            new_panel.inherit(inherited(self.runner.snapshot, old, ended,
                                        who=self.names.name(old)))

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
    def new_recording(self) -> Path:
        """Close the current session file (it can then be downloaded) and start a new one.
        Runs on the physics thread, between steps."""
        from app.session.recorder import Recorder

        def do(r: SimRunner) -> Path:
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

        file = self.runner.call(do)
        self.replay_view.sessions_changed()  # every client's session list refreshes
        return file

    # ------------------------------------------------------------------ other sources
    def pause_live_scene(self, owner: int | None = None, close=None) -> None:
        """Stop drawing the live simulation (e.g. while client ``owner`` replays a recorded
        session; ``close`` ends that replay when the client loses control or leaves); the
        physics and the panels carry on."""
        if owner is not None:
            self.holdings.replay_opened(owner, close or (lambda: None))
        self._live_scene = False

    def resume_live_scene(self, owner: int | None = None) -> None:
        if owner is not None:
            if self.holdings.replay_holder not in (None, owner):
                self.replay_view.closed(owner)
                return  # another client's replay holds the scene now
            self.holdings.replay_closed(owner)
            self.replay_view.closed(owner)
        with self._scene_lock:
            self.scene.caption(None)
            self.scene.force_resend()
        self._live_scene = True

    def show_snapshot(self, snap, owner: int | None = None) -> None:
        """Draw ``snap`` (a :class:`~app.ui.runner.Snapshot`, e.g. a replayed frame); with
        ``owner``, only while that client's replay holds the scene."""
        if owner is not None and (owner != self.holdings.replay_holder or self._live_scene):
            return
        with self._scene_lock:
            self.scene.sync(snap)

    def show_replay_frame(self, owner: int, name: str, replay, snap) -> None:
        """Draw ``snap``, a frame of client ``owner``'s replay of session ``name``, while
        that replay holds the scene, with a caption in the scene; everyone's banner and the
        owner's read-outs and plots follow it (:class:`~app.ui.replay_view.ReplayView`)."""
        if owner != self.holdings.replay_holder or self._live_scene:
            return
        snap = self.replay_view.frame(owner, name, replay, snap)
        with self._scene_lock:  # (resume_live_scene lets go of the holder before it locks)
            if owner != self.holdings.replay_holder or self._live_scene:
                self.replay_view.closed(owner)  # it closed meanwhile: no stale banner
                return
            self.scene.sync(snap)
            self.scene.caption(f"Replay of {name} at t = {snap.time:.1f} s",
                               snap.payload_pos + (0.0, 0.0, 0.6))

    # ------------------------------------------------------------------ drags
    def _attach_drive_handle(self) -> None:
        @self.scene.handle.on_drag("left")
        async def _(event) -> None:  # async: phases arrive in order on the event loop
            self.on_handle_drag(event)

    def on_handle_drag(self, event) -> None:
        """Dragging the ball above the ego is a joystick in the ego's frame: forward/back
        drives, left/right turns; the drive holds until the drag ends, or until its client
        loses control or leaves (:class:`~app.ui.handover.Holdings`)."""
        cid = event.client_id
        try:
            if event.phase == "end":
                self.holdings.drag_end(cid)
                return
            self.lock.check(cid)
            yaw = self.runner.snapshot.planar[0][2]
            dx = float(event.end_position[0]) - float(event.start_position[0])
            dy = float(event.end_position[1]) - float(event.start_position[1])
            fwd = (dx * math.cos(yaw) + dy * math.sin(yaw)) / HANDLE_RANGE
            turn = (-dx * math.sin(yaw) + dy * math.cos(yaw)) / HANDLE_RANGE
            self.holdings.drag(cid, fwd, turn)
            snap = self.runner.snapshot
            if not snap.running and not snap.dropped:
                self.runner.play()
        except (NotInControl, ValueError, TypeError, IndexError):
            pass

    def on_payload_drag(self, event) -> None:
        """A drag on the payload (any grabbable body: :class:`~app.ui.grab.Grabs`)."""
        self.grabs.on_drag(event, "payload")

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
                self.holdings.tick(now=time.monotonic())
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


def main(argv: list[str] | None = None) -> int:
    """``python -m app serve`` (see :mod:`app.ui.serve_cli`)."""
    from app.ui.serve_cli import main as serve_main

    return serve_main(argv)


if __name__ == "__main__":
    sys.exit(main())
