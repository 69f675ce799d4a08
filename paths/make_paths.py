"""Regenerate the example path files in this folder.

    python paths/make_paths.py [--gradual-sine SOURCE.csv]

``gradual_sine.csv`` is the paper's own training path and is not generated: it is copied
byte for byte from ``--gradual-sine`` when given (e.g. the project's shared
``data/GradualSine.csv``), and otherwise left as it is.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def generated_paths() -> dict:
    """File name -> points, for every generated file."""
    from app import paths as p

    return {
        # Unseen variable curvature: wavelength 10 -> 6 m, amplitude 0.7 -> 0.35 m,
        # 14 m in x, radius >= 2.7 m.
        "variable_curvature.csv": p.variable_sine(spacing=0.005),
        # Constant curvature, sparse waypoints as in the paper: radius 4 m, 8.4 m (120 deg).
        "constant_curvature.csv": p.arc(radius=4.0, angle=2.1, spacing=0.1),
        "straight_5m.csv": p.straight(length=5.0, spacing=0.005),
        "s_curve.csv": p.s_curve(radius=3.0, angle=math.pi / 3, lead=1.0, spacing=0.005),
        "lane_change.csv": p.lane_change(offset=1.0, length=6.0, lead=1.0, spacing=0.005),
        "figure_eight.csv": p.figure_eight(radius=2.0, crossing=math.pi / 3, spacing=0.005),
        "lab_loop.csv": p.lab_loop(radius=2.0, spacing=0.005),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gradual-sine", type=Path, help="the paper's GradualSine.csv")
    parser.add_argument("--out", type=Path, default=HERE, help="output folder")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE.parent))
    from app import paths as p

    args.out.mkdir(parents=True, exist_ok=True)
    for name, points in generated_paths().items():
        p.save_path(args.out / name, points)
        print(f"{name}: {len(points)} points, {p.Path(points).length:.2f} m")
    if args.gradual_sine is not None:
        p.load_path(args.gradual_sine)  # refuse to copy a bad file
        shutil.copyfile(args.gradual_sine, args.out / "gradual_sine.csv")
        print(f"gradual_sine.csv: copied from {args.gradual_sine}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
