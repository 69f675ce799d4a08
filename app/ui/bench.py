"""``python -m app bench --ui --clients N --mode M``: the web app under N real websocket
clients, with controller M (policy, baseline or manual).

The app runs in this process (physics thread, UI thread, viser's event loop) on a free
port, at 1x speed on the gradual sine, in demo mode without a pause between laps (so a lap
that ends does not end the measurement). ``policy`` runs the app's default policy;
``manual`` drives the pair as a held key would, re-sending the drive every 0.1 s. The
clients run in a separate process (:mod:`app.ui.wsclient`), so their decoding does not
compete for this process's GIL: they connect like a browser, decode every frame, and count
the frames that move a robot or the payload. Reported: the fraction of control periods
that missed their wall-clock deadline, the real-time factor (simulated time over wall
time), scene updates per second per client (min and mean), and the physics thread's CPU
time over wall time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from app.paths import TrackedPath
from app.sim.world import CONTROL_DT

ROOT = Path(__file__).resolve().parents[2]
TARGET_MISSED = 0.01
TARGET_UPDATES = 30.0
TARGET_RTF = 0.99  # real time within 1%
MODES = ("policy", "baseline", "manual")
DRIVE_PERIOD = 0.1  # s between re-sent manual drives (the teleop timeout is 0.5 s)


def _drive_while(runner, stop: threading.Event) -> None:
    """Hold the stick forward, slightly left, as a held key or the /teleop page would."""
    while not stop.wait(DRIVE_PERIOD):
        runner.teleop_drive(1.0, 0.2)


def _start(app, mode: str, stop: threading.Event) -> None:
    """Put ``mode`` in charge and run (manual: held on a thread until ``stop``)."""
    runner = app.runner
    if mode == "manual":
        runner.set_mode("manual").result(5)
        runner.play().result(5)
        threading.Thread(target=_drive_while, args=(runner, stop), daemon=True,
                         name="bench-drive").start()
        return
    app.demo.pause_s = 0.0
    app.demo.set(on=True, controller=mode).result(5)
    if runner.snapshot.mode != mode:
        raise RuntimeError(f"bench: the {mode} controller is not available "
                           f"({runner.snapshot.policy_error})")


def _result(app, clients: int, stats: dict, res: dict, syncs: float) -> dict:
    """The bench's figures from the runner's ``stats`` and the clients' ``res``."""
    runner = app.runner
    rates = res["rates"]
    snap = runner.snapshot
    result = {
        "clients": clients,
        "seconds": round(res["seconds"], 2),
        "controller": snap.mode,
        "speed": snap.speed,
        "control_periods": stats["steps"],
        "realtime_factor": round(stats["steps"] * CONTROL_DT / stats["wall_s"], 4)
        if stats["wall_s"] > 0 else 0.0,
        "laps": app.demo.state.laps + app.demo.state.restarts,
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
                    "updates_per_s_per_client": f">= {TARGET_UPDATES:g}",
                    "realtime_factor": f">= {TARGET_RTF}"},
    }
    result["ok"] = bool(result["missed_deadline_fraction"] < TARGET_MISSED
                        and min(rates) >= TARGET_UPDATES and not res["errors"]
                        and result["realtime_factor"] >= TARGET_RTF)
    return result


def ui_bench(clients: int = 4, seconds: float = 30.0, path: str | None = None,
             warmup: float = 3.0, mode: str = "baseline") -> dict:
    from app.ui.server import DEFAULT_POLICY, App

    if mode not in MODES:
        raise ValueError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    sys.setswitchinterval(0.001)
    path_file = path or str(ROOT / "paths" / "gradual_sine.csv")
    policy = str(ROOT / DEFAULT_POLICY) if mode == "policy" else None
    app = App(TrackedPath.from_file(path_file), port=0, policy_file=policy, verbose=False,
              load_policy_async=False, paths_dir=str(ROOT / "paths")).start()
    proc = None
    stop_drive = threading.Event()
    try:
        runner = app.runner
        _start(app, mode, stop_drive)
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
        return _result(app, clients, stats, json.loads(out.strip().splitlines()[-1]),
                       syncs)
    finally:
        stop_drive.set()
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5)
        app.stop()
