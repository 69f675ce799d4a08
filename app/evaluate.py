"""Headless evaluation: ``python -m app eval`` (one episode) and ``python -m app table``
(the paper's Table I and II for one controller, beside the paper's simulation figures)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path as FsPath

from app.cli import print_result
from app.control.base import Controller
from app.episode import BUMP_LAYOUTS, Episode, place_bumps, sim_config_for
from app.metrics import PAPER_TABLE_I, PAPER_TABLE_II
from app.paths import Path, PathError
from app.sim.world import World
from app.task import TaskConfig

ROOT = FsPath(__file__).resolve().parents[1]
PATHS_DIR = ROOT / "paths"
DEFAULT_POLICY = ROOT / "policies" / "policy.pt"
TABLE_PATHS = {"variable": PATHS_DIR / "variable_curvature.csv",
               "constant": PATHS_DIR / "constant_curvature.csv"}
BUMP_PATH = PATHS_DIR / "straight_5m.csv"
CONTROLLERS = ("policy", "baseline", "reactive")


def make_controller(name: str, path: Path | None = None, policy: str | None = None
                    ) -> Controller:
    if name == "baseline":
        from app.control.baseline import BaselineController

        return BaselineController(path)
    if name == "reactive":
        from app.control.reactive import ReactiveController

        return ReactiveController()
    if name == "policy":
        from app.control.policy import PolicyController

        return PolicyController.load(policy or DEFAULT_POLICY)
    raise ValueError(f"controller: expected one of {', '.join(CONTROLLERS)}, got {name!r}")


def run_episode(path: Path, controller: Controller, payload: str = "S1",
                height: str | float = "max", bumps: str = "none", seed: int = 0,
                recorder=None) -> dict:
    world = World(sim_config_for(path, payload, height, seed))
    place_bumps(world, path, bumps)
    episode = Episode(world, path, controller, TaskConfig.for_evaluation(path))
    if recorder is not None:
        recorder.attach(episode)
    try:
        result = episode.run()
    finally:
        if recorder is not None:
            recorder.close()
    result.update(path=path.source, controller=controller.name, payload=payload,
                  height=height, bumps=bumps, seed=seed)
    return result


def _height(value: str) -> str | float:
    if value in ("max", "mid"):
        return value
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected max, mid or metres, got {value!r}") from None


def _parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--controller", choices=CONTROLLERS, default="baseline")
    p.add_argument("--policy", help="policy file (.pt), default policies/policy.pt")
    p.add_argument("--seed", type=int, default=0)
    return p


def eval_main(argv: list[str]) -> int:
    p = _parser("python -m app eval", "run one headless episode and print its metrics")
    p.add_argument("--path", required=True, help="path file (CSV x,y)")
    p.add_argument("--height", type=_height, default="max", help="max, mid or metres")
    p.add_argument("--payload", choices=("S1", "S2"), default="S1")
    p.add_argument("--bumps", choices=tuple(BUMP_LAYOUTS), default="none")
    p.add_argument("--record", help="write the session recording here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    try:
        path = Path.from_file(args.path)
    except PathError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    recorder = None
    if args.record:
        from app.session.recorder import Recorder

        recorder = Recorder(args.record)
    controller = make_controller(args.controller, path, args.policy)
    result = run_episode(path, controller, args.payload, args.height, args.bumps, args.seed,
                         recorder)
    print_result(result, args.json)
    return 0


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
    out = FsPath(args.out or f"table_{args.controller}.json")
    if out.parent and not out.parent.exists():
        raise ValueError(f"--out: folder {out.parent} does not exist")
    runs = table_runs()
    results = []
    for run in tqdm(runs, desc=f"table ({args.controller})", file=sys.stderr,
                    disable=args.no_progress):
        path = Path.from_file(run["path"])
        controller = make_controller(args.controller, path, args.policy)
        r = run_episode(path, controller, run["payload"], run["height"], run["bumps"],
                        args.seed)
        r.update(table=run["table"], kind=run["kind"], path=str(run["path"].name))
        results.append(r)
    md = markdown_table(results, args.controller)
    print(md)
    out.write_text(json.dumps({"controller": args.controller, "seed": args.seed,
                               "results": results}, indent=1))
    print(f"\nwrote {out}", file=sys.stderr)
    return 0
