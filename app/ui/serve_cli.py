"""``python -m app serve``: flags, checks, the links to hand out, and a clean stop.

Every flag is checked before anything starts; a bad one is one line on stderr and exit
status 2 (usage only with ``--help``). A busy ``--port`` is an error (viser would quietly
take the next free port). SIGTERM and SIGINT stop the app the same way: the physics and UI
threads end and the session recording gets its end line.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from app.cli import CliError, Parser, fail, seed_type, terminate_on_signals
from app.limits import POLICY_MAX_BYTES
from app.paths import PathError, TrackedPath
from app.paths.checks import prepare_user_path
from app.safefiles import check_input
from app.ui.access import AccessConfig, AccessError

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PATH = "paths/gradual_sine.csv"
# The app's default: our own layout, which completes every Table I path without a drop;
# the paper layout (policies/policy.pt, for the paper's node) is one --policy away.
DEFAULT_POLICY = "policies/preview/policy.pt"


def _default(rel: str) -> str:
    """``rel`` from the working directory if it is there, else from the repository."""
    return rel if Path(rel).exists() else str(ROOT / rel)


def parser() -> Parser:
    p = Parser(prog="python -m app serve", description="the browser app")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1, loopback only; any other "
                        "address needs access tokens, see README: Security)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--token", help="the driver token (may take control); generated when "
                                   "tokens are on and none is given; giving one turns "
                                   "tokens on, also on loopback")
    p.add_argument("--viewer-token", help="the viewer token (watch only); generated if not "
                                          "given")
    p.add_argument("--open-demo", action="store_true",
                   help="with tokens on, let clients without a token watch (not drive)")
    p.add_argument("--policy", default=_default(DEFAULT_POLICY),
                   help=f"TorchScript policy file (default {DEFAULT_POLICY})")
    p.add_argument("--path", default=_default(DEFAULT_PATH),
                   help=f"path CSV file, header x,y (default {DEFAULT_PATH})")
    p.add_argument("--paths-dir", default=_default("paths"),
                   help="where the path list and Save live (default paths/)")
    p.add_argument("--seed", type=seed_type, default=0)
    p.add_argument("--sessions-dir", default="sessions",
                   help="where every run is recorded (default sessions/)")
    p.add_argument("--no-record", action="store_true", help="do not record sessions")
    p.add_argument("--demo", action="store_true",
                   help="demo mode: the controller loops the path by itself (restarting after "
                        "the end or a drop), keys drive only in Manual, every screen starts "
                        "in the kiosk view")
    p.add_argument("--demo-cycle", action="store_true",
                   help="with --demo: each lap on the next file of --paths-dir")
    p.add_argument("--demo-controller", choices=("policy", "baseline"), default="policy",
                   help="with --demo: the controller shown (default policy; the baseline "
                        "if the policy cannot load)")
    return p


def _check(args) -> tuple[TrackedPath, AccessConfig]:
    if not (0 <= args.port <= 65535):
        raise CliError(f"--port: must be 0..65535, got {args.port}")
    try:
        path = prepare_user_path(TrackedPath.from_file(args.path))[0]
    except PathError as exc:
        raise CliError(f"--path: {exc}") from None
    if not Path(args.paths_dir).is_dir():
        raise CliError(f"--paths-dir: {args.paths_dir} is not a directory")
    if args.demo_cycle and not args.demo:
        raise CliError("--demo-cycle: needs --demo")
    if Path(args.policy).exists() or Path(args.policy).is_symlink():
        check_input(args.policy, POLICY_MAX_BYTES, "--policy")
    sessions = Path(args.sessions_dir)
    if not args.no_record and sessions.exists() and not sessions.is_dir():
        raise CliError(f"--sessions-dir: {sessions} is not a directory")
    access = AccessConfig(host=args.host, token=args.token, viewer_token=args.viewer_token,
                          open_demo=args.open_demo)
    return path, access


def main(argv: list[str] | None = None) -> int:
    from app.ui.server import App

    try:
        args = parser().parse_args(argv)
        path, access = _check(args)
    except (CliError, AccessError, OSError) as exc:
        return fail(exc)
    sys.setswitchinterval(0.001)  # the physics thread gets the GIL back quickly
    try:
        app = App(path, host=args.host, port=args.port, policy_file=args.policy,
                  paths_dir=args.paths_dir, seed=args.seed,
                  sessions_dir=None if args.no_record else args.sessions_dir,
                  access=access, kiosk=args.demo).start()
        if args.demo:
            app.demo.set(on=True, cycle=args.demo_cycle, controller=args.demo_controller)
    except AccessError as exc:
        return fail(exc)
    except OSError as exc:
        return fail(f"cannot serve on {args.host}:{args.port} ({exc.strerror or exc})")
    try:
        # The handlers first, then the banner: whoever waits for the banner may signal at once.
        with terminate_on_signals():
            _banner(app, args.host)
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0


def _banner(app, host: str) -> None:
    """The URLs to open (the tokens' links where access needs them)."""
    from app.ui.teleop_link import teleop_url

    if app.access.required:
        print(f"Diablo pair on {host}:{app.port}, access tokens on (Ctrl+C to quit):",
              flush=True)
        for who, url in app.links():
            print(f"  {who}: {url}", flush=True)
    else:
        print(f"Diablo pair: open {app.url} (Ctrl+C to quit)", flush=True)
    print(f"  teleop page (hold-to-drive: keyboard, gamepad, phone): {teleop_url(app.url)}",
          flush=True)


__all__ = ["main", "parser", "DEFAULT_PATH", "DEFAULT_POLICY"]
