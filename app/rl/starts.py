"""Starts off the path: ``python -m app.rl.validate POLICY --starts``.

No route of the validation or test sets starts off the path, but a teleop handover or a
real robot does. A paper-layout policy cannot see which side it starts on (e_c is
unsigned), and a ``speed_side`` policy's side estimate can keep a wrong first guess: the
``blend`` and ``midpoint`` policies settled up to 5.7 cm off a straight path, for good,
from starts where the ``heading`` one shipped before them came back, and exported with
``--side-start probation`` (the shipped paper policy) came back from 27-32 of the 32 by 5 s
(policies/TRAINING_LOG.md). This
set starts the pair aligned with a straight dense path, :data:`OFFSETS` to either side,
with S1 and S2 at both heights, and reports when it is back within :data:`BACK_CTE` for
good and how far off it ends.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import replace

import numpy as np

from app.rl.validate import CASES

OFFSETS = (-0.15, -0.1, -0.05, -0.03, 0.03, 0.05, 0.1, 0.15)  # m, + left of the path
BACK_CTE = 0.015  # m: "back on the path"
BACK_BY = 5.0  # s: a start counts as recovered if it is back by then
SECONDS = 8.0  # s of each episode


def straight_path():
    from app import paths as P

    return P.TrackedPath(P.straight(10.0, 0.005), "straight_10m")


def run_start(job) -> dict:
    """:func:`start_episode` of ``policy`` (a .pt file, or ``baseline``)."""
    policy, offset, payload, height = job
    from app.control.policy import PolicyController
    from app.evaluate import make_controller

    path = straight_path()
    ctrl = (make_controller("baseline", path) if policy == "baseline"
            else PolicyController.load(policy))
    return start_episode(ctrl, path, offset, payload, height)


def start_episode(ctrl, path, offset: float, payload: str, height: str) -> dict:
    """One episode of ``ctrl`` on ``path`` (:func:`straight_path`: along +x from the
    origin), started ``offset`` m left of it and aligned with it: ``back_s`` (the time from
    which |CTE| stays under BACK_CTE; None if it is not under it at the end), ``final_cte``
    (mean |CTE| over the last second), ``cte_max`` and ``ended`` (the episode ended early:
    a drop or another failure)."""
    from app.episode import Episode, sim_config_for
    from app.sim.world import CONTROL_DT, World
    from app.task import TaskConfig

    config = replace(sim_config_for(path, payload, height, 0), start=(0.6, offset, 0.0))
    episode = Episode(World(config), path, ctrl, TaskConfig.for_evaluation(path))
    cte, ended = [], False
    for _ in range(round(SECONDS / CONTROL_DT)):
        step = episode.step()
        cte.append(abs(float(step.result.geo_cte[0])))
        if step.done:
            ended = not episode.summary()["completed"]
            break
    cte = np.array(cte)
    off = np.nonzero(cte >= BACK_CTE)[0]
    if not len(off):
        back = 0.0
    elif off[-1] == len(cte) - 1:
        back = None  # still off at the end
    else:
        back = float((off[-1] + 1) * CONTROL_DT)
    last = cte[-round(1.0 / CONTROL_DT):]
    return {"offset": offset, "payload": payload, "height": height, "ended": ended,
            "back_s": None if ended else back, "final_cte": float(last.mean()),
            "cte_max": float(cte.max())}


def _why_not_back(r: dict) -> str:
    where = f"{r['offset']:+.2f} m {r['payload']} {r['height']}"
    if r["ended"]:
        return f"{where}: ended early"
    if r["back_s"] is None:
        return f"{where}: {r['final_cte']:.3f} m off at {SECONDS:g} s"
    return f"{where}: back at {r['back_s']:.1f} s"


def validate_starts(policy: str, workers: int = 2, offsets=OFFSETS) -> dict:
    """The summary of ``policy`` over every start: how many are back within BACK_CTE by
    BACK_BY seconds, the latest return, the largest final offset (also its ``score``, for
    validate's choice of the best) and which are not back."""
    jobs = [(policy, d, pl, h) for d in offsets for pl, h in CASES]
    with mp.get_context("spawn").Pool(workers) as pool:
        results = pool.map(run_start, jobs)
    late = [r for r in results if r["back_s"] is None or r["back_s"] > BACK_BY]
    returns = [r["back_s"] for r in results if r["back_s"] is not None]
    final_max = max(r["final_cte"] for r in results)
    return {
        "policy": policy, "set": "starts", "episodes": len(results),
        "back": len(results) - len(late), "ended": sum(r["ended"] for r in results),
        "back_s_max": max(returns) if len(returns) == len(results) else None,
        "final_cte_max": final_max, "not_back": [_why_not_back(r) for r in late],
        "score": final_max, "results": results,
    }
