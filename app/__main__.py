"""``python -m app <command>``: serve (default), eval, table, train, export, drive, bench."""

from __future__ import annotations

import sys

from app.cli import (
    EXIT_INTERRUPTED,
    EXIT_SIMULATION_FAILED,
    CliError,
    Parser,
    SimulationFailed,
    fail,
    one_line_argparse,
    print_result,
)

COMMANDS = ("serve", "eval", "table", "train", "export", "drive", "bench")


def _serve(argv: list[str]) -> int:
    from app.ui.server import main as serve_main

    return serve_main(argv)


def _bench(argv: list[str]) -> int:
    p = Parser(prog="python -m app bench", description="benchmarks")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--ui", action="store_true", help="benchmark the web app with clients")
    p.add_argument("--clients", type=int, default=4)
    p.add_argument("--mode", choices=("policy", "baseline", "manual"), default="baseline",
                   help="--ui: the controller in charge (default baseline)")
    p.add_argument("--train", action="store_true", help="benchmark the training env")
    p.add_argument("--backend", choices=("mujoco", "warp"), default="mujoco",
                   help="--train: physics engine")
    p.add_argument("--num-envs", type=int, default=128, help="--train: worlds")
    p.add_argument("--workers", type=int, default=None,
                   help="--train: worker processes (default 2; 1 with --backend warp)")
    args = p.parse_args(argv)
    if args.seconds <= 0 or args.clients < 1:
        raise CliError("--seconds and --clients must be positive")
    if args.ui:
        from app.ui.bench import ui_bench

        result = ui_bench(clients=args.clients, seconds=max(args.seconds, 30.0),
                          mode=args.mode)
    elif args.train:
        from app.rl.bench import train_bench

        workers = args.workers or (1 if args.backend == "warp" else 2)
        result = train_bench(seconds=args.seconds, num_envs=args.num_envs, workers=workers,
                             backend=args.backend)
    else:
        from app.bench import physics_bench

        result = physics_bench(seconds=args.seconds)
    print_result(result, args.json)
    return 0


def _lazy(module: str, func: str = "main"):
    def run(argv: list[str]) -> int:
        mod = __import__(module, fromlist=[func])
        return getattr(mod, func)(argv)

    return run


HANDLERS = {
    "serve": _serve,
    "eval": _lazy("app.evaluate", "eval_main"),
    "table": _lazy("app.evaluate", "table_main"),
    "train": _lazy("app.rl.train_cli", "main"),
    "export": _lazy("app.session.export", "main"),
    "drive": _lazy("app.ros.drive", "main"),
    "bench": _bench,
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print("commands: " + ", ".join(COMMANDS) + "; `python -m app <command> --help`")
        return 0
    command = argv.pop(0) if argv and argv[0] in COMMANDS else "serve"
    try:
        with one_line_argparse():
            return HANDLERS[command](argv) or 0
    except SimulationFailed as exc:
        return fail(exc, EXIT_SIMULATION_FAILED)
    except (CliError, ValueError, OSError) as exc:
        return fail(exc)
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] == "app":
            raise  # a bug of ours, not a missing dependency
        return fail(f"`{command}` needs the module {exc.name!r}, which is not installed")
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
