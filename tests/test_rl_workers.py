"""Training worker processes: the same transitions as in-process, and a shutdown that always
ends (success, a failing or killed worker, Ctrl-C)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from app.rl.env import EnvConfig, VecPathEnv, WorldBatch, split_by_path
from app.rl.workers import WorkerError
from tests.support import default_sigint

ROOT = Path(__file__).resolve().parents[1]


def _alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _wait_gone(pids, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids), [p for p in pids if _alive(p)]


def test_split_by_path_gives_each_worker_whole_paths():
    parts = split_by_path(128, 8, 2)
    assert [len(p) for p in parts] == [64, 64]
    assert sorted(np.concatenate(parts).tolist()) == list(range(128))
    assert [sorted(set((p % 8).tolist())) for p in parts] == [[0, 1, 2, 3], [4, 5, 6, 7]]
    assert [len(p) for p in split_by_path(5, 8, 2)] == [3, 2]
    assert len(split_by_path(1, 8, 2)) == 1
    assert [len(p) for p in split_by_path(10, 1, 3)] == [4, 3, 3]  # one path: split it


def test_workers_give_the_same_transitions_as_in_process_batches():
    """The process machinery moves data only: each worker's slice stepped here, with the same
    seeds and actions (noise on), gives bit-identical observations, rewards and flags."""
    cfg = EnvConfig(num_envs=6, num_workers=2, seed=3, time_limit=0.5)  # all end at step 25
    env = VecPathEnv(cfg)
    try:
        assert len(env.slices) == 2
        ref = [WorldBatch(cfg, ids) for ids in env.slices]
        got = env.reset()
        for b, ids in zip(ref, env.slices, strict=True):
            for g, w in zip(got, b.reset_all(), strict=True):
                np.testing.assert_array_equal(g[ids], w)
        rng = np.random.default_rng(1)
        ended_any = False
        for _ in range(60):
            act = rng.normal([0.3, 0.0, 0.3, 0.0, 0.0], 0.3, (6, 5))
            got = env.step(act)
            rows = np.zeros((6, got[5].shape[1]))
            for b, ids in zip(ref, env.slices, strict=True):
                want = b.step(act[ids])
                for g, w in zip(got[:5], want[:5], strict=True):
                    np.testing.assert_array_equal(g[ids], w)
                rows[ids[want[3]]] = want[5]
            np.testing.assert_array_equal(got[5], rows[got[3]])  # the ended episodes' records
            ended_any |= bool(got[3].any())
        assert ended_any
    finally:
        env.close()


def test_a_killed_worker_raises_a_one_line_error_naming_it():
    env = VecPathEnv(EnvConfig(num_envs=4, num_workers=2))
    pids = env.worker_pids
    try:
        env.reset()
        env.step(np.zeros((4, 5)))
        os.kill(pids[1], signal.SIGKILL)
        with pytest.raises(WorkerError, match=r"training worker 1 \(pid \d+\) was killed by "
                                               r"signal 9") as err:
            for _ in range(100):
                env.step(np.zeros((4, 5)))
        assert "\n" not in str(err.value)
    finally:
        env.close()
    _wait_gone(pids)


def test_an_error_in_a_worker_comes_back_as_one_line_and_stops_the_pool():
    bad = EnvConfig(num_envs=4, num_workers=2, paths=[("one_point", np.zeros((1, 2)))])
    with pytest.raises(WorkerError, match=r"training worker [01] failed during start: "
                                           r"PathError: .*one_point") as err:
        VecPathEnv(bad)
    assert "\n" not in str(err.value)


def _children(pid: int) -> list[int]:
    """The worker processes (spawned children running multiprocessing.spawn) of ``pid``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[1]) == pid and b"spawn_main" in cmd:
            out.append(int(entry))
    return out


def _start_training(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "train", "--iterations", "1000", "--num-envs", "4",
         "--workers", "2", "--log-dir", str(tmp_path), "--no-progress"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=default_sigint)
    deadline = time.monotonic() + 120
    # Training has started once the first iteration is logged.
    while not (tmp_path / "curve.jsonl").exists():
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.monotonic() < deadline, "training did not start"
        time.sleep(0.2)
    workers = _children(proc.pid)
    assert len(workers) == 2, workers
    return proc, workers


def test_training_exits_promptly_with_one_line_when_a_worker_is_killed(tmp_path):
    proc, workers = _start_training(tmp_path)
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err[-3000:]
    assert len(lines) == 1 and "training worker 0" in lines[0] and "signal 9" in lines[0], err
    _wait_gone(workers)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_training_stopped_by_a_signal_saves_its_policy_and_takes_its_workers_along(
        tmp_path, sig):
    proc, workers = _start_training(tmp_path)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-3000:]
    _wait_gone(workers)
    assert "Traceback" not in err, err[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stopped"].startswith("interrupted"), summary
    assert summary["iterations"] >= 1 and summary["checkpoint"].endswith("final.pt")
    saved = torch.load(tmp_path / "final.pt", weights_only=False)
    assert saved["iter"] == summary["last_iteration"]
    assert (tmp_path / "policy.onnx").is_file() and (tmp_path / "layout.json").is_file()


def test_workers_that_die_while_starting_do_not_hang_the_main_process(tmp_path):
    """A script without the ``__main__`` guard: every spawned worker re-runs it and dies while
    bootstrapping. CPython's spawn writes its payload into the child's pipe while holding
    the pipe's read end itself, so a payload over 64 KiB (the training paths) used to block
    the main process for ever; the pool keeps that payload small and reports the death."""
    script = tmp_path / "no_guard.py"
    script.write_text("from app.rl.env import EnvConfig, VecPathEnv\n"
                      "VecPathEnv(EnvConfig(num_envs=4, num_workers=2))\n")
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode != 0
    assert "WorkerError: training worker" in proc.stderr and "during start" in proc.stderr
