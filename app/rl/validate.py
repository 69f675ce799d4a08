"""Validation on held-out generated paths: ``python -m app.rl.validate RUN_OR_POLICY ...``.

The paths come from the validation seed stream of :mod:`app.rl.routes` (never trained on,
never a ``table`` path) plus a 180-degree turn at the drawing tool's 0.8 m radius, each at
both heights with S1 and S2, no noise; every episode runs through :class:`app.episode.Episode`
exactly as ``eval`` does. Given a run folder, it validates every ``export_*`` checkpoint
(and the final one) and names the best: no drops, every path completed, then the lowest
mean of CTE RMSE / 0.025 + HE RMSE / 0.05 (the issue's bars).

``--kinds`` runs a third set instead: kinds of path the route generator does not make at
all (:func:`kind_paths`), to see whether a policy tracks what users draw rather than what
it was trained on. ``--bumps`` runs bumps (:func:`bump_cases`): Table II's straight with
its single and dual bumps, a bump in the middle of a 0.8 m U-turn, and three skewed bumps
of different heights along a held-out route. ``--starts`` starts the pair off a straight
path (:mod:`app.rl.starts`). ``--turns`` runs the 0.8 m U-turn, left and right, dense and at
0.1 m spacing, after each of :data:`TURN_LEADS` (:func:`turn_sweep`): which state a turn
finds the pair in is chance, and one lead-in per set made a policy look sound in the turn
that fails it after most others (policies/TRAINING_LOG.md). ``--choose`` runs the
validation set and the validation sweep of each policy and ranks by both
(:func:`choice_key`). ``baseline`` as a target runs the classical baseline on the same set.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import sys
from pathlib import Path

import numpy as np

from app import paths as P
from app.paths.generators import figure_eight, lane_change
from app.paths.smoothing import smooth_polyline
from app.rl.routes import TEST, VALIDATION, routes
from app.task import DISTANCE_LIMITS

CASES = [(payload, height) for payload in ("S1", "S2") for height in ("max", "mid")]
# m of straight before the turn: the test sweep's, and validation's (others, fewer)
TURN_LEADS = tuple(round(1.5 + 0.1 * i, 1) for i in range(11))
VALIDATION_TURN_LEADS = (1.55, 1.75, 1.95, 2.15, 2.35)
VALIDATION_ROUTES = 3  # generated routes of a set (with its three U-turns: 24 episodes)
U_TURN_BAR = 0.08  # m: the paper layout's bar on a U-turn's CTE maximum (the issue's)


def u_turn(radius: float = 0.8, spacing: float = 0.005, left: bool = True, lead: float = 1.5
           ) -> np.ndarray:
    k = (1.0 if left else -1.0) / radius
    return P._arc_line([(lead, 0.0), (math.pi * radius, k), (1.5, 0.0)], spacing)


def validation_paths(count: int = VALIDATION_ROUTES, test: bool = False, seed: int = 0
                     ) -> list[tuple[str, np.ndarray]]:
    """Held-out routes and 180-degree turns at 0.8 m: left (dense and sparse) and right (a
    left turn is the paper node's hard case: its follower formula nears its singularity).
    ``test``: the test set instead, for reported figures: routes of another seed stream,
    never used to choose a checkpoint, and the turns with a longer lead-in (right sparse
    instead of left sparse); ``seed`` draws other routes of that stream (0: the test set
    every figure in policies/ was measured on)."""
    if test:
        return [*routes(count, seed, TEST, length=10.0), ("test_u_turn_0.8m", u_turn(lead=2.0)),
                ("test_u_turn_0.8m_right_sparse", u_turn(spacing=0.1, left=False, lead=2.0)),
                ("test_u_turn_0.8m_right", u_turn(left=False, lead=2.0))]
    return [*routes(count, 0, VALIDATION, length=10.0), ("u_turn_0.8m", u_turn()),
            ("u_turn_0.8m_sparse", u_turn(spacing=0.1)),
            ("u_turn_0.8m_right", u_turn(left=False))]


def turn_sweep(test: bool = True) -> list[tuple[str, np.ndarray]]:
    """The 0.8 m U-turn, left and right, dense and at 0.1 m spacing, after each lead-in of
    :data:`TURN_LEADS` (44 paths; ``test=False``: :data:`VALIDATION_TURN_LEADS`, 20 paths,
    to choose on). Every entry differs in the state the pair is in when the turn starts
    (its sway, the side estimate's error, where between two waypoints it is on 0.1 m
    spacing), and a policy that fails one entry in several fails the turn: the validation
    and test sets each hold one lead-in per turn."""
    return [(f"sweep_u_turn_0.8m{'' if left else '_right'}{'_sparse' if sparse else ''}"
             f"_lead{lead}", u_turn(spacing=0.1 if sparse else 0.005, left=left, lead=lead))
            for left in (True, False) for sparse in (False, True)
            for lead in (TURN_LEADS if test else VALIDATION_TURN_LEADS)]


def _drawn(rng: np.random.Generator, corners: int = 7) -> np.ndarray:
    """A random path as a user might click it (legs of 1.5-3 m, turns up to 90 degrees),
    smoothed by the drawing tool's own smoother to its 0.8 m radius."""
    pts, heading = [np.zeros(2)], 0.0
    for _ in range(corners):
        heading += rng.uniform(-1.6, 1.6)
        pts.append(pts[-1] + rng.uniform(1.5, 3.0) * np.array([math.cos(heading),
                                                               math.sin(heading)]))
    return smooth_polyline(np.array(pts), 0.8, 0.005)


def kind_paths() -> list[tuple[str, np.ndarray]]:
    """Kinds of path that neither training nor validation has: a self-crossing
    figure-eight of 1 m loops, a zig-zag and a run of hairpins as the drawing tool smooths
    clicked corners, a lane change of 0.5 m in 1.5 m (0.86 m radius at its tightest), two
    random drawn paths, and two of them again at 0.1 m spacing."""
    drawn = np.random.default_rng(12345)
    zigzag = smooth_polyline(np.array([(0, 0), (2, 1), (4, -1), (6, 1), (8, -1), (10, 0)],
                                      float), 0.8, 0.005)
    hairpins = smooth_polyline(np.array([(0, 0), (3, 0), (3, 2), (0, 2), (0, 4), (3, 4)],
                                        float), 0.8, 0.005)
    drawn_a, drawn_b = _drawn(drawn), _drawn(drawn)
    return [("kind_figure_eight_1m", figure_eight(radius=1.0)), ("kind_zigzag", zigzag),
            ("kind_hairpins", hairpins), ("kind_lane_change_0.5m", lane_change(0.5, 1.5)),
            ("kind_drawn_a", drawn_a), ("kind_drawn_b", drawn_b),
            ("kind_zigzag_sparse", P.resample(zigzag, 0.1)),
            ("kind_drawn_a_sparse", P.resample(drawn_a, 0.1))]


def bump_cases() -> list[tuple[str, np.ndarray, object]]:
    """(name, points, bumps) of the bump set: the straight 5 m of Table II with its single
    and dual 3 cm bumps; a 3 cm bump across the middle of a left 0.8 m U-turn (one wheel
    lifted while the pair turns); a route of the test stream with bumps of 2, 3 and 3 cm,
    skewed by up to 0.15 rad. No bump set is ever used to choose a checkpoint."""
    from app.evaluate import BUMP_PATH

    straight = P.TrackedPath.from_file(BUMP_PATH).points
    turn = u_turn()
    ((route_name, route),) = routes(1, 0, TEST, length=10.0)
    return [("bumps_single", straight, "single"), ("bumps_dual", straight, "dual"),
            ("bumps_u_turn_0.8m", turn, [(1.5 + math.pi * 0.8 / 2, 0.03, 0.0)]),
            (f"bumps_{route_name}", route,
             [(2.5, 0.02, 0.15), (5.0, 0.03, -0.1), (7.5, 0.03, 0.05)])]


def _run(job) -> dict:
    policy, name, pts, payload, height, bumps = job
    from app.cli import SimulationFailed
    from app.control.policy import PolicyController
    from app.evaluate import make_controller, run_episode

    path = P.TrackedPath(pts, name)
    ctrl = (make_controller("baseline", path) if policy == "baseline"
            else PolicyController.load(policy))
    try:
        r = run_episode(path, ctrl, payload, height, bumps)
    except SimulationFailed as exc:  # counted as a failed episode, not a crash of the set
        r = {"completed": False, "dropped": False, "physics_failed": str(exc)}
    r.update(path=name, spacing=path.spacing, payload=payload, height=height)
    return r


def why_not_completed(r: dict) -> str | None:
    """Why an episode of :func:`_run` did not complete (None if it did): the termination it
    ended on, with the robots' distance range for the distance limit."""
    if r.get("physics_failed"):
        return "physics failed"
    if r.get("completed"):
        return None
    lo, hi = DISTANCE_LIMITS
    reasons = [("dropped", "payload dropped"), ("off_path", "off the path (e_c >= 0.5 m)"),
               ("bad_distance", f"robots {r.get('robot_distance_min', math.nan):.3f}-"
                                f"{r.get('robot_distance_max', math.nan):.3f} m apart "
                                f"(limits {lo}-{hi} m)"),
               ("timeout", "time limit")]
    return "; ".join(text for key, text in reasons if r.get(key)) or "not finished"


def validate(policy: str, count: int = VALIDATION_ROUTES, workers: int = 2, test: bool = False,
             kinds: bool = False, bumps: bool = False, turns: bool = False,
             routes_seed: int = 0) -> dict:
    """The summary of ``policy`` (a .pt file, or ``baseline``) on the validation set (the
    test set with ``test``, :func:`kind_paths` with ``kinds``, :func:`bump_cases` with
    ``bumps``, :func:`turn_sweep` with ``turns``), every path at both heights with S1 and
    S2. Metrics are over the episodes the physics completed; ``physics_failed`` counts the
    others. ``routes_seed``: other routes of the test stream (``test`` only)."""
    named = (kind_paths() if kinds else turn_sweep(test) if turns
             else validation_paths(count, test, routes_seed))
    cases = bump_cases() if bumps else [(name, pts, "none") for name, pts in named]
    jobs = [(policy, name, pts, pl, h, b) for name, pts, b in cases for pl, h in CASES]
    with mp.get_context("spawn").Pool(workers) as pool:
        everything = pool.map(_run, jobs)
    name = ("bumps" if bumps else "kinds" if kinds else "test_turns" if turns and test
            else "turns" if turns else "test" if test else "validation")
    return summarise(policy, name, everything)


def summarise(policy: str, set_name: str, everything: list[dict]) -> dict:
    """The summary of one set's episodes (:func:`_run`'s rows): drops, completion, CTE RMSE
    over dense and 0.1 m-spaced paths, HE RMSE, the U-turns' maxima and how many are over
    :data:`U_TURN_BAR`, the score that chooses a checkpoint, and the rows themselves."""
    results = [r for r in everything if "physics_failed" not in r]
    dense = [r for r in results if r["spacing"] < 0.05]
    sparse = [r for r in results if r["spacing"] >= 0.05]
    turns = [r for r in results if "u_turn" in r["path"]]

    def over(rows: list[dict], key: str, how=np.mean) -> float | None:
        return float(how([r[key] for r in rows])) if rows else None

    def turn_max(side: str | None) -> float | None:
        return over([r for r in turns
                     if side is None or ("_right" in r["path"]) == (side == "right")],
                    "cte_max", np.max)

    summary = {
        "policy": policy,
        "set": set_name,
        "episodes": len(everything),
        "dropped": sum(r["dropped"] for r in results),
        "completed": sum(r["completed"] for r in results),
        "physics_failed": len(everything) - len(results),
        "cte_rmse_dense": over(dense, "cte_rmse"),
        "cte_rmse_sparse": over(sparse, "cte_rmse"),
        "he_rmse": over(results, "he_rmse"),
        "cte_max_u_turn": turn_max(None),
        "cte_max_u_turn_left": turn_max("left"),
        "cte_max_u_turn_right": turn_max("right"),
        "cte_max_u_turn_dense": over([r for r in turns if r["spacing"] < 0.05], "cte_max",
                                     np.max),
        "cte_max_u_turn_sparse": over([r for r in turns if r["spacing"] >= 0.05], "cte_max",
                                      np.max),
        "u_turns_over_bar": sum(r["cte_max"] > U_TURN_BAR for r in turns),
        "u_turns": len(turns),
        "cte_max": over(results, "cte_max", np.max),
        "worst_cte_rmse_dense": over(dense, "cte_rmse", np.max),
        "robot_distance_min": over(results, "robot_distance_min", np.min),
        "robot_distance_max": over(results, "robot_distance_max", np.max),
        "not_completed": [f"{r['path']} {r['payload']} {r['height']}: {why}"
                          for r in everything if (why := why_not_completed(r))],
    }
    known = summary["cte_rmse_dense"] is not None and summary["he_rmse"] is not None
    summary["score"] = ((summary["cte_rmse_dense"] / 0.025 + summary["he_rmse"] / 0.05) / 2
                        if known else math.inf)
    summary["results"] = everything
    return summary


def _policy_files(targets: list[str], every: int, last: int) -> list[Path]:
    """The policies a command line names: files and ``baseline`` as given, and for a run
    folder every ``every``-th of its exports (the last ``last`` of them) and its final one."""
    files: list[Path] = []
    for t in map(Path, targets):
        if str(t) == "baseline" or not t.is_dir():
            files.append(t)
            continue
        exports = sorted(t.glob("export_*/policy.pt"),
                         key=lambda f: int(f.parent.name.split("_")[1]))[::every]
        if last:
            exports = exports[-last:]
        files += exports + ([t / "policy.pt"] if (t / "policy.pt").exists() else [])
    return files


def choice_key(summary: dict, sweep: dict | None = None) -> tuple:
    """How a policy ranks (the least is best): a drop or an incomplete path first, then,
    given a turn sweep (:func:`turn_sweep`), its U-turns over :data:`U_TURN_BAR`, then the
    score. ``--choose`` ranks by the validation set and the validation sweep: the rule
    that chose the shipped paper policy (policies/TRAINING_LOG.md)."""
    ok = summary["dropped"] == 0 and summary["completed"] == summary["episodes"]
    return (not ok, sweep["u_turns_over_bar"] if sweep else 0, summary["score"])


def _summaries(policy: str, args: argparse.Namespace) -> tuple[list[dict], tuple]:
    """The summaries of one policy that a command line asks for, and its rank."""
    if args.starts:
        from app.rl.starts import validate_starts  # it imports this module's CASES

        s = validate_starts(policy, args.workers)
        return [s], (s["back"] != s["episodes"], 0, s["score"])
    s = validate(policy, args.count, args.workers, args.test, args.kinds, args.bumps,
                 args.turns, args.routes_seed)
    if not args.choose:
        return [s], choice_key(s, s if args.turns else None)
    sweep = validate(policy, workers=args.workers, turns=True)
    return [s, sweep], choice_key(s, sweep)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app.rl.validate", description=__doc__)
    p.add_argument("targets", nargs="+",
                   help="policy files (.pt), training run folders, or baseline")
    p.add_argument("--count", type=int, default=VALIDATION_ROUTES,
                   help="generated routes (with the set's U-turns; every export of the "
                        "paper and preview policies was chosen on 3)")
    p.add_argument("--every", type=int, default=1, help="validate every k-th export")
    p.add_argument("--last", type=int, default=0, help="only the last N exports of a run")
    p.add_argument("--out", help="JSON lines file to append the summaries to")
    p.add_argument("--workers", type=int, default=2, help="episodes run in parallel")
    p.add_argument("--test", action="store_true",
                   help="the test set (another seed stream; report it, never select on it)")
    p.add_argument("--routes-seed", type=int, default=0,
                   help="with --test: other routes of the test stream (0: the test set "
                        "policies/ reports; any other: routes no figure has used)")
    p.add_argument("--kinds", action="store_true",
                   help="path kinds the route generator does not make (figure-eight, "
                        "zig-zag, hairpins, a quick lane change, drawn paths)")
    p.add_argument("--bumps", action="store_true",
                   help="bumps: Table II's straight (single, dual), a bump in a U-turn, "
                        "skewed bumps along a held-out route")
    p.add_argument("--turns", action="store_true",
                   help="the 0.8 m U-turns (left, right, dense, 0.1 m) after 5 lead-ins "
                        "of 1.55-2.35 m (with --test: 11 others, 1.5-2.5 m): how often a "
                        "policy fails the turn; the best is the one with fewest over 0.08 m")
    p.add_argument("--starts", action="store_true",
                   help="starts 3-15 cm to either side of a straight path: when the pair "
                        "is back on it (app/rl/starts.py)")
    p.add_argument("--choose", action="store_true",
                   help="the validation set and the validation turn sweep of each policy; "
                        "the best has every path complete, then the fewest swept U-turns "
                        "over 0.08 m, then the best validation score (how the shipped paper "
                        "policy was chosen)")
    args = p.parse_args(argv)
    test_routes = args.test and not args.turns  # --turns --test is the test set's turns
    sets = (test_routes, args.kinds, args.bumps, args.turns, args.starts, args.choose)
    if sum(sets) > 1 or (args.choose and args.test):
        p.error("--test, --kinds, --bumps, --turns, --starts and --choose are different "
                "sets: give one (--turns --test: the test set's turns)")
    if args.routes_seed and (not args.test or args.turns):
        p.error("--routes-seed: with --test (other routes of the test stream)")
    if not 0 <= args.routes_seed < 2**32:
        p.error(f"--routes-seed {args.routes_seed}: 0..4294967295")
    best = None
    for f in _policy_files(args.targets, args.every, args.last):
        summaries, key = _summaries(str(f), args)
        for s in summaries:
            print(json.dumps({k: v for k, v in s.items() if k != "results"}), flush=True)
            if args.out:
                with open(args.out, "a") as fh:
                    fh.write(json.dumps(s) + "\n")
        if best is None or key < best[0]:
            best = (key, str(f))
    if best:
        print(f"best: {best[1]}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
