"""Generated paths that look like what users draw: straight runs, gentle and tight turns down
to the drawing tool's minimum radius (0.8 m), S-bends, 180-degree turns and lane changes,
at 0.005 m and 0.1 m spacing, in any direction.

Training and validation draw from disjoint seed streams (``TRAIN`` and ``VALIDATION``), and
neither is a ``table`` path or a file in ``paths/``. ``REVERSALS`` and ``U_TURNS`` are
training-only streams of :func:`reversal_pieces` and :func:`u_turn_pieces` routes
(``train --reversal-routes``, ``train --u-turn-routes``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from app import paths as P

MIN_RADIUS = 0.8  # m, the drawing tool's smoothing radius
TRAIN, VALIDATION, TEST = 0, 1, 2  # seed streams (TEST: for the figures, never selected on)
REVERSALS = 3  # training only: routes of back-to-back opposite arcs (reversal_pieces)
REVERSAL_RADIUS = 1.5  # m: the widest arc of a reversal route
U_TURNS = 4  # training only: routes of 180-degree turns, half at 0.1 m spacing (u_turn_pieces)
U_TURN_RADIUS = 1.2  # m: the widest 180-degree turn of a U-turn route


def _radius(rng: np.random.Generator, low: float, high: float) -> float:
    return float(math.exp(rng.uniform(math.log(low), math.log(high))))


def random_pieces(rng: np.random.Generator, length: float) -> list[tuple[float, float]]:
    """(length, curvature) pieces: a lead-in straight, then random manoeuvres."""
    pieces = [(float(rng.uniform(1.0, 1.5)), 0.0)]
    total = pieces[0][0]
    while total < length:
        kind = rng.choice(["straight", "turn", "s_bend", "u_turn", "lane_change"],
                          p=[0.2, 0.3, 0.2, 0.1, 0.2])
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if kind == "straight":
            new = [(float(rng.uniform(0.5, 3.0)), 0.0)]
        elif kind == "turn":
            r, a = _radius(rng, MIN_RADIUS, 6.0), float(rng.uniform(0.3, 2.0))
            new = [(r * a, sign / r)]
        elif kind == "u_turn":
            r = _radius(rng, MIN_RADIUS, 2.5)
            new = [(r * math.pi, sign / r)]
        elif kind == "s_bend":
            r, a = _radius(rng, MIN_RADIUS, 4.0), float(rng.uniform(0.4, 1.3))
            new = [(r * a, sign / r), (r * a, -sign / r)]
        else:
            r, a = _radius(rng, 1.5, 6.0), float(rng.uniform(0.2, 0.6))
            new = [(r * a, sign / r), (float(rng.uniform(0.0, 1.0)), 0.0), (r * a, -sign / r)]
        pieces += new
        total += sum(p[0] for p in new)
    pieces.append((1.0, 0.0))  # a straight run-out past the goal region
    return pieces


def reversal_pieces(rng: np.random.Generator, length: float) -> list[tuple[float, float]]:
    """(length, curvature) pieces: a lead-in straight, then arcs of 0.8-1.5 m radius, each
    turning the other way from the last, mostly with no straight between. Why: the paper
    layout's failures gather where the curvature reverses at the tightest radii (it sees
    the reversal only once the heading error has grown), and a route of
    :func:`random_pieces` holds such a reversal in 14% of routes (policies/TRAINING_LOG.md)."""
    pieces = [(float(rng.uniform(1.0, 1.5)), 0.0)]
    total, sign = pieces[0][0], 1.0 if rng.random() < 0.5 else -1.0
    while total < length:
        r, a = _radius(rng, MIN_RADIUS, REVERSAL_RADIUS), float(rng.uniform(0.5, 1.6))
        new = [(r * a, sign / r)]
        if rng.random() < 0.25:
            new.append((float(rng.uniform(0.2, 1.0)), 0.0))
        pieces += new
        total += sum(p[0] for p in new)
        sign = -sign
    pieces.append((1.0, 0.0))
    return pieces


def u_turn_pieces(rng: np.random.Generator, length: float) -> list[tuple[float, float]]:
    """(length, curvature) pieces: a lead-in straight, then 180-degree turns at 0.8-1.2 m
    radius with straights of 0.5-2 m between, each turning the other way from the last (a
    serpentine, so the route never runs over itself). Why: on a 0.1 m-spaced path the
    paper's e_h takes the heading of the segment after the nearest waypoint, so on an arc
    of radius r a payload exactly on it reads a sawtooth of 0 to 0.1/r rad (0 to 0.125 at
    0.8 m, 0.06 on average) that the policy must learn to read as "on the arc", not steer
    against; the usual routes hold few tight 180-degree turns at 0.1 m spacing, and that is
    where the paper layout's policies fail (policies/TRAINING_LOG.md)."""
    pieces = [(float(rng.uniform(1.0, 1.5)), 0.0)]
    total, sign = pieces[0][0], 1.0 if rng.random() < 0.5 else -1.0
    while total < length:
        r = _radius(rng, MIN_RADIUS, U_TURN_RADIUS)
        new = [(r * math.pi, sign / r), (float(rng.uniform(0.5, 2.0)), 0.0)]
        pieces += new
        total += sum(p[0] for p in new)
        sign = -sign
    pieces.append((1.0, 0.0))
    return pieces


Pieces = Callable[[np.random.Generator, float], list[tuple[float, float]]]


def random_route(rng: np.random.Generator, length: float = 14.0,
                 dense_fraction: float = 0.6, pieces: Pieces = random_pieces) -> np.ndarray:
    """One path of about ``length`` metres from the origin in a random direction."""
    spacing = 0.005 if rng.random() < dense_fraction else 0.1
    yaw = float(rng.uniform(-math.pi, math.pi))
    return P._arc_line(pieces(rng, length), spacing, start=(0.0, 0.0, yaw))


def routes(count: int, seed: int, stream: int = TRAIN, length: float = 14.0
           ) -> list[tuple[str, np.ndarray]]:
    """``count`` named paths from a seed stream (training and validation never overlap)."""
    rng = np.random.default_rng([stream, seed])
    kind, pieces, dense_fraction = STREAMS[stream]
    return [(f"{kind}_{seed}_{i}", random_route(rng, length, dense_fraction, pieces))
            for i in range(count)]


# seed stream: route names, how they are made, the share at 0.005 m spacing (else 0.1 m)
STREAMS: dict[int, tuple[str, Pieces, float]] = {
    TRAIN: ("train", random_pieces, 0.6), VALIDATION: ("val", random_pieces, 0.6),
    TEST: ("test", random_pieces, 0.6), REVERSALS: ("reversal", reversal_pieces, 0.6),
    U_TURNS: ("u_turn", u_turn_pieces, 0.5)}
