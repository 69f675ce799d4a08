"""``python -m app eval`` / ``table`` as a user runs them: output contract and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _app(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "app", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_eval_json_contract():
    proc = _app("eval", "--path", "paths/straight_5m.csv", "--controller", "baseline",
                "--height", "mid", "--payload", "S2", "--bumps", "single", "--seed", "3",
                "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    for key in ("cte_rmse", "he_rmse", "cte_max", "he_max", "dropped", "completed",
                "sim_time_s", "steps", "geo_cte_rmse", "geo_he_rmse"):
        assert key in r, key
    assert r["completed"] and not r["dropped"] and r["steps"] > 100


BAD_FILES = {
    "empty": "",
    "header_only": "x,y\n",
    "one_point": "x,y\n1,2\n",
    "duplicates_only": "x,y\n1,2\n1,2\n1,2\n",
    "nan": "x,y\n0,0\nnan,1\n2,2\n",
    "text_in_number": "x,y\n0,0\n1,abc\n",
    "wrong_columns": "x,y\n0,0\n1,2,3\n",
}


@pytest.mark.parametrize("kind", [*BAD_FILES, "huge", "missing"])
def test_bad_path_files_give_one_line_and_exit_2(tmp_path, kind):
    f = tmp_path / f"{kind}.csv"
    if kind == "huge":
        with open(f, "w") as out:
            out.write("x,y\n")
            line = "123456.789012,654321.098765\n"
            out.write(line * (6_000_000 // len(line)))
    elif kind != "missing":
        f.write_text(BAD_FILES[kind])
    proc = _app("eval", "--path", str(f), "--json", timeout=60)
    assert proc.returncode == 2, (kind, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert f.name in err, err
    assert proc.stdout == ""


def test_bad_flags_exit_2():
    proc = _app("eval", "--path", "paths/straight_5m.csv", "--payload", "S9", timeout=60)
    assert proc.returncode == 2 and "S9" in proc.stderr
    proc = _app("eval", "--path", "paths/straight_5m.csv", "--height", "tall", timeout=60)
    assert proc.returncode == 2


def test_table_baseline_prints_markdown_and_writes_json(tmp_path):
    out = tmp_path / "t.json"
    proc = _app("table", "--controller", "baseline", "--out", str(out), "--no-progress",
                timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert "| S1 | max | variable |" in proc.stdout and "| dual |" in proc.stdout
    results = json.loads(out.read_text())["results"]
    assert len(results) == 10  # 8 Table I configurations + 2 bump runs
    assert all(r["completed"] and not r["dropped"] for r in results)
