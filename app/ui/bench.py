"""``python -m app bench --ui --clients N``: the web app under N real websocket clients.

The app runs in this process (physics thread, UI thread, viser's event loop) on a free
port, with the baseline controller at 1x speed on the gradual sine. The clients run in a
separate process (:mod:`app.ui.wsclient`), so their decoding does not compete for this
process's GIL: they connect like a browser, decode every frame, and count the frames that
move a robot or the payload. Reported: the fraction of control periods that missed their
wall-clock deadline, scene updates per second per client (min and mean), and the physics
thread's CPU time over wall time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from app.paths import TrackedPath

ROOT = Path(__file__).resolve().parents[2]
TARGET_MISSED = 0.01
TARGET_UPDATES = 30.0


def ui_bench(clients: int = 4, seconds: float = 30.0, path: str | None = None,
             warmup: float = 3.0) -> dict:
    from app.ui.server import App

    sys.setswitchinterval(0.001)
    path_file = path or str(ROOT / "paths" / "gradual_sine.csv")
    app = App(TrackedPath.from_file(path_file), port=0, policy_file=None, verbose=False,
              load_policy_async=False, paths_dir=str(ROOT / "paths")).start()
    proc = None
    try:
        runner = app.runner
        runner.set_mode("baseline").result(5)
        runner.play().result(5)
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get(
            "PYTHONPATH", ""))
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.ui.wsclient", f"ws://127.0.0.1:{app.port}",
             "--clients", str(clients), "--seconds", str(seconds), "--warmup", str(warmup)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=str(ROOT))
        time.sleep(warmup)
        runner.reset_stats()
        syncs0, t0 = app.scene.updates, time.perf_counter()
        out, err = proc.communicate(timeout=seconds + warmup + 60)
        t1 = time.perf_counter()
        stats = runner.stats_dict()
        syncs = (app.scene.updates - syncs0) / (t1 - t0)
        if proc.returncode != 0:
            raise RuntimeError(f"bench clients failed: {err.strip().splitlines()[-1:]}")
        res = json.loads(out.strip().splitlines()[-1])
        rates = res["rates"]
        snap = runner.snapshot
        result = {
            "clients": clients,
            "seconds": round(res["seconds"], 2),
            "controller": snap.mode,
            "speed": snap.speed,
            "control_periods": stats["steps"],
            "missed_deadlines": stats["missed"],
            "missed_deadline_fraction": round(stats["missed_deadline_fraction"], 5),
            "max_lateness_ms": round(stats["max_lateness_ms"], 2),
            "updates_per_s_per_client": {"min": round(min(rates), 2),
                                         "mean": round(sum(rates) / len(rates), 2)},
            "scene_syncs_per_s": round(syncs, 2),
            "bytes_per_s_per_client": round(sum(res["bytes"]) / len(res["bytes"])
                                            / res["seconds"]),
            "physics_cpu_share": round(stats["physics_cpu_share"], 4),
            "client_errors": res["errors"],
            "ui_errors": app.ui_errors[:5],
            "targets": {"missed_deadline_fraction": f"< {TARGET_MISSED}",
                        "updates_per_s_per_client": f">= {TARGET_UPDATES:g}"},
        }
        result["ok"] = bool(result["missed_deadline_fraction"] < TARGET_MISSED
                            and min(rates) >= TARGET_UPDATES and not res["errors"])
        return result
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5)
        app.stop()
