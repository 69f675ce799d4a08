"""Headless evaluation: ``python -m app eval`` (one episode) and ``python -m app table``
(the paper's Table I and II for one controller, beside the paper's simulation figures)."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from app.cli import (
    CliError,
    Parser,
    SimulationFailed,
    print_result,
    seed_type,
    terminate_on_signals,
)
from app.control.base import Controller
from app.episode import BUMP_LAYOUTS, Episode, place_bumps, sim_config_for
from app.limits import LIMITS, WORLD_RADIUS
from app.metrics import PAPER_TABLE_I, PAPER_TABLE_II
from app.paths import PathError, TrackedPath
from app.paths.checks import OutsideWorld, check_user_path, check_world
from app.safefiles import check_output, open_output
from app.sim.world import CONTROL_DT, World
from app.task import TaskConfig

ROOT = Path(__file__).resolve().parents[1]
PATHS_DIR = ROOT / "paths"
DEFAULT_POLICY = ROOT / "policies" / "policy.pt"
TABLE_PATHS = {"variable": PATHS_DIR / "variable_curvature.csv",
               "constant": PATHS_DIR / "constant_curvature.csv"}
BUMP_PATH = PATHS_DIR / "straight_5m.csv"
CONTROLLERS = ("policy", "baseline", "reactive")
# What `eval --record NAME` writes, by the end of NAME (None: the session file itself).
RECORD_FORMATS = {".session.jsonl": None, ".jsonl": None, ".mcap": "mcap", ".bag": "bag",
                  ".csv": "csv"}


def make_controller(name: str, path: TrackedPath | None = None, policy: str | None = None
                    ) -> Controller:
    if name == "baseline":
        from app.control.baseline import BaselineController

        return BaselineController(path)
    if name == "reactive":
        from app.control.reactive import ReactiveController

        return ReactiveController()
    if name == "policy":
        from app.policy_guard import GuardedPolicy, load_policy

        return GuardedPolicy(load_policy(policy or DEFAULT_POLICY))
    raise ValueError(f"controller: expected one of {', '.join(CONTROLLERS)}, got {name!r}")


def run_episode(path: TrackedPath, controller: Controller, payload: str = "S1",
                height: str | float = "max", bumps="none", seed: int = 0,
                recorder=None) -> dict:
    """Run one episode; :class:`~app.cli.SimulationFailed` if the physics fails (the
    world's NaN check) or the pair leaves the simulated world. ``bumps``: a layout name,
    or (arc length, height, skew) triples (:func:`~app.episode.place_bumps`)."""
    try:
        check_world(path)
    except OutsideWorld as exc:
        raise SimulationFailed(f"{exc}; the simulation cannot run there") from None
    world = World(sim_config_for(path, payload, height, seed))
    place_bumps(world, path, bumps)
    episode = Episode(world, path, controller, TaskConfig.for_evaluation(path))
    if recorder is not None:
        recorder.attach(episode)
    try:
        result = _run(episode, path)
    finally:
        if recorder is not None:
            recorder.close()
    result.update(path=path.source, controller=controller.name, payload=payload,
                  height=height, bumps=bumps, seed=seed)
    return result


def _run(episode: Episode, path: TrackedPath) -> dict:
    """:meth:`Episode.run`, stopping at the first sign of a physics failure."""
    t0 = time.perf_counter()
    limit = int(episode.task_config.time_limit / CONTROL_DT) + 1
    last = None
    for _ in range(limit):
        last = episode.step()
        err = last.info.physics_error
        poses = episode.world.planar_poses()
        if err or not all(math.isfinite(v) for v in poses.ravel()) or \
                max(math.hypot(x, y) for x, y, _ in poses) > 2 * WORLD_RADIUS:
            why = err or "the robots left the simulated world"
            raise SimulationFailed(f"{path.source}: the physics failed at t = "
                                   f"{episode.world.time:.2f} s ({why}); no metrics")
        if last.done:
            break
    return episode.summary(time.perf_counter() - t0)


def _height(value: str) -> str | float:
    if value in ("max", "mid"):
        return value
    try:
        return LIMITS["leg_height"].check(float(value))
    except ValueError:
        lo, hi = LIMITS["leg_height"].lo, LIMITS["leg_height"].hi
        raise argparse.ArgumentTypeError(f"expected max, mid or metres in {lo:g}..{hi:g}, "
                                         f"got {value!r}") from None


def _parser(prog: str, description: str) -> Parser:
    p = Parser(prog=prog, description=description)
    p.add_argument("--controller", choices=CONTROLLERS,
                   help="default: policy with --policy, else baseline")
    p.add_argument("--policy", help="policy file (.pt), default policies/policy.pt")
    p.add_argument("--seed", type=seed_type, default=0, help="0..4294967295")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    return p


def controller_choice(args: argparse.Namespace) -> str:
    """The controller flags resolved: ``--policy FILE`` alone means the policy (running the
    baseline beside a named policy file would report the wrong controller's figures), and
    ``--policy`` with another controller is an error."""
    if args.controller is None:
        return "policy" if args.policy else "baseline"
    if args.policy and args.controller != "policy":
        raise CliError(f"--policy {args.policy} is for --controller policy, not "
                       f"--controller {args.controller}")
    return args.controller


def record_format(name: str) -> str | None:
    """The export format ``eval --record NAME`` writes (None: a session file)."""
    low = name.lower()
    for suffix, fmt in RECORD_FORMATS.items():
        if low.endswith(suffix):
            return fmt
    raise CliError(f"--record: {name}: say the format with the name: .session.jsonl (a "
                   f"session), .mcap, .bag or .csv")


def _record_outputs(out: Path, fmt: str | None) -> list[Path]:
    if fmt == "csv":
        return [out, out.with_name(out.stem + ".meta.json")]
    return [out]


def eval_main(argv: list[str]) -> int:
    p = _parser("python -m app eval", "run one headless episode and print its metrics")
    p.add_argument("--path", required=True, help="path file (CSV x,y)")
    p.add_argument("--height", type=_height, default="max", help="max, mid or metres")
    p.add_argument("--payload", choices=("S1", "S2"), default="S1")
    p.add_argument("--bumps", choices=tuple(BUMP_LAYOUTS), default="none")
    p.add_argument("--record", help="record the run here: NAME.session.jsonl, or NAME.mcap, "
                                    "NAME.bag, NAME.csv (exported when the run ends)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    args.controller = controller_choice(args)
    # Every flag is checked before anything is created.
    try:
        path = check_user_path(TrackedPath.from_file(args.path), world=False)
    except PathError as exc:
        raise CliError(str(exc)) from None
    controller = make_controller(args.controller, path, args.policy)
    out = fmt = None
    if args.record:
        out = Path(args.record)
        fmt = record_format(args.record)
        inputs = [args.path] + ([args.policy] if args.policy else [])
        for target in _record_outputs(out, fmt):
            check_output(target, inputs=inputs, force=args.force, what="--record")
    with terminate_on_signals():
        result = _eval_recorded(path, controller, args, out, fmt)
    print_result(result, args.json)
    return 0


def _eval_recorded(path: TrackedPath, controller: Controller, args, out: Path | None,
                   fmt: str | None) -> dict:
    if out is None:
        return run_episode(path, controller, args.payload, args.height, args.bumps,
                           args.seed)
    try:
        check_world(path)  # before a file is created for the recording
    except OutsideWorld as exc:
        raise SimulationFailed(f"{exc}; the simulation cannot run there") from None
    from app.session.recorder import Recorder

    if fmt is None:
        os.close(open_output(out, force=args.force, what="--record"))
        return run_episode(path, controller, args.payload, args.height, args.bumps,
                           args.seed, Recorder(out, source="eval"))
    from app.session.export import export_session

    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".session.jsonl",
                               dir=out.parent)
    os.close(fd)
    try:
        try:
            result = run_episode(path, controller, args.payload, args.height, args.bumps,
                                 args.seed, Recorder(tmp, source="eval"))
        finally:  # an interrupted run is exported as far as it went
            export_session(tmp, fmt, out, force=args.force)
    finally:
        os.unlink(tmp)
    return result


def table_runs() -> list[dict]:
    runs = []
    for (payload, height, kind) in PAPER_TABLE_I:
        runs.append(dict(table="I", payload=payload, height=height, kind=kind,
                         path=TABLE_PATHS[kind], bumps="none"))
    for bumps in PAPER_TABLE_II:
        runs.append(dict(table="II", payload="S1", height="max", kind="straight",
                         path=BUMP_PATH, bumps=bumps))
    return runs


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4f}"


def markdown_table(results: list[dict], controller: str) -> str:
    lines = [f"### Table I: {controller} vs the paper's simulation (RMSE, paper metric)", "",
             "| payload | height | path | CTE | paper CTE | HE | paper HE | geo CTE | completed "
             "| dropped |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if r["table"] != "I":
            continue
        paper = PAPER_TABLE_I[(r["payload"], r["height"], r["kind"])]
        lines.append(f"| {r['payload']} | {r['height']} | {r['kind']} | {_fmt(r['cte_rmse'])} | "
                     f"{_fmt(paper['cte'])} | {_fmt(r['he_rmse'])} | {_fmt(paper['he'])} | "
                     f"{_fmt(r['geo_cte_rmse'])} | {r['completed']} | {r['dropped']} |")
    lines += ["", f"### Table II: {controller}, straight line over bumps (paper: hardware)", "",
              "| bumps | CTE | paper CTE | HE | paper HE | completed | dropped |",
              "|---|---|---|---|---|---|---|"]
    for r in results:
        if r["table"] != "II":
            continue
        paper = PAPER_TABLE_II[r["bumps"]]
        lines.append(f"| {r['bumps']} | {_fmt(r['cte_rmse'])} | {_fmt(paper['cte'])} | "
                     f"{_fmt(r['he_rmse'])} | {_fmt(paper['he'])} | {r['completed']} | "
                     f"{r['dropped']} |")
    return "\n".join(lines)


def table_main(argv: list[str]) -> int:
    from tqdm import tqdm

    p = _parser("python -m app table", "run the paper's Table I and II for one controller")
    p.add_argument("--out", help="JSON results file (default table_<controller>.json)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    args.controller = controller_choice(args)
    out = Path(args.out or f"table_{args.controller}.json")
    check_output(out, force=args.force, what="--out")
    runs = table_runs()
    results = []
    for run in tqdm(runs, desc=f"table ({args.controller})", file=sys.stderr,
                    disable=args.no_progress):
        path = TrackedPath.from_file(run["path"])
        controller = make_controller(args.controller, path, args.policy)
        r = run_episode(path, controller, run["payload"], run["height"], run["bumps"],
                        args.seed)
        r.update(table=run["table"], kind=run["kind"], path=str(run["path"].name))
        results.append(r)
    md = markdown_table(results, args.controller)
    print(md)
    fd = open_output(out, force=args.force, what="--out")
    with os.fdopen(fd, "w") as fh:
        fh.write(json.dumps({"controller": args.controller, "seed": args.seed,
                             "results": results}, indent=1))
    print(f"\nwrote {out}", file=sys.stderr)
    return 0
