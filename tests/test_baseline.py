"""The classical baseline on every path in paths/, both heights, both payloads."""

from pathlib import Path

import pytest

from app.control.baseline import BaselineController
from app.evaluate import run_episode
from app.paths import TrackedPath

PATHS = sorted((Path(__file__).resolve().parents[1] / "paths").glob("*.csv"))


@pytest.mark.parametrize("file", PATHS, ids=[p.stem for p in PATHS])
def test_baseline_completes_every_path_within_the_bar(file):
    path = TrackedPath.from_file(file)
    sparse = path.spacing > 0.05
    for payload in ("S1", "S2"):
        for height in ("max", "mid"):
            r = run_episode(path, BaselineController(path), payload, height)
            label = f"{file.stem} {payload} {height}"
            assert r["completed"], f"{label}: not completed {r}"
            assert not r["dropped"], label
            assert r["cte_rmse"] <= (0.06 if sparse else 0.05), f"{label}: {r['cte_rmse']}"
            assert r["he_rmse"] <= 0.1, f"{label}: {r['he_rmse']}"
