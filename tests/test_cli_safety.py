"""Issue 11, the command line: outputs are regular files only (FIFOs and device nodes made
in tmp_path are refused and left as they were), every flag is checked before anything is
created, existing files are kept without --force, inputs are read with limits, failures
are one line with their own exit status, and SIGTERM/SIGINT close recordings.

Nothing outside tmp_path is read or written (no test touches /dev)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from app import paths
from app.__main__ import main as app_main
from app.control.baseline import BaselineController
from app.episode import Episode, sim_config_for
from app.paths import TrackedPath, save_path
from app.session.format import load_session
from app.session.recorder import Recorder
from app.sim.world import World
from app.task import TaskConfig
from tests.support import default_sigint

ROOT = Path(__file__).resolve().parents[1]
EXIT_SIMULATION = 4


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    """A 5 m straight path file, made in a temporary folder."""
    file = tmp_path_factory.mktemp("p") / "straight_5m.csv"
    save_path(file, paths.straight(5.0))
    return file


def run(argv: list[str], capsys, timeout: float = 120.0) -> tuple[int, str, str]:
    """``python -m app ARGV`` in this process; a hang (a FIFO opened blocking) fails."""
    out: dict = {}
    t = threading.Thread(target=lambda: out.update(rc=app_main(list(argv))), daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), f"{argv} hangs"
    cap = capsys.readouterr()
    return out["rc"], cap.out, cap.err


def one_line_error(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "usage:" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])


def fifo(tmp_path: Path, name: str = "pipe") -> Path:
    p = tmp_path / name
    os.mkfifo(p)
    return p


def char_device(tmp_path: Path, name: str = "null", minor: int = 3) -> Path:
    """A character device node in tmp_path (the numbers of the null or zero device)."""
    p = tmp_path / name
    os.mknod(p, stat.S_IFCHR | 0o600, os.makedev(1, minor))
    return p


def untouched(p: Path, kind) -> bool:
    return kind(os.lstat(p).st_mode)


@pytest.fixture(scope="module")
def session(tmp_path_factory, straight) -> Path:
    file = tmp_path_factory.mktemp("s") / "run.session.jsonl"
    path = TrackedPath.from_file(straight)
    ep = Episode(World(sim_config_for(path)), path, BaselineController(path),
                 TaskConfig.for_evaluation(path))
    rec = Recorder(file)
    rec.attach(ep)
    for _ in range(100):
        ep.step()
    rec.close()
    return file


# ----------------------------------------------------------------------------- export
def test_export_never_writes_onto_a_fifo_a_device_or_a_folder(session, tmp_path, capsys):
    targets = {"fifo": (fifo(tmp_path), stat.S_ISFIFO),
               "device": (char_device(tmp_path), stat.S_ISCHR),
               "folder": (tmp_path, stat.S_ISDIR)}
    for fmt in ("mcap", "bag", "csv"):
        for name, (target, kind) in targets.items():
            for force in ([], ["--force"]):
                rc, out, err = run(["export", str(session), "--to", fmt, "--out", str(target),
                                    *force], capsys)
                assert rc == 2, (fmt, name, force, err)
                one_line_error(err, str(target))
                assert untouched(target, kind), (fmt, name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null", "pipe"]


def test_export_keeps_an_existing_file_unless_forced(session, tmp_path, capsys):
    out = tmp_path / "x.mcap"
    out.write_bytes(b"precious")
    rc, _, err = run(["export", str(session), "--to", "mcap", "--out", str(out)], capsys)
    assert rc == 2 and out.read_bytes() == b"precious"
    one_line_error(err, "exists", "--force")
    rc, _, err = run(["export", str(session), "--to", "mcap", "--out", str(out), "--force"],
                     capsys)
    assert rc == 0, err
    assert out.read_bytes()[:5] == b"\x89MCAP"


def test_export_refuses_inputs_that_are_not_regular_files(tmp_path, capsys):
    for src in (fifo(tmp_path), char_device(tmp_path, "zero", 5), tmp_path):
        rc, _, err = run(["export", str(src), "--to", "csv", "--out",
                          str(tmp_path / "o.csv")], capsys, timeout=30)
        assert rc == 2, src
        one_line_error(err, str(src))
    assert not (tmp_path / "o.csv").exists()


# ------------------------------------------------------------------------------- eval
def test_eval_reads_paths_only_from_regular_files(tmp_path, capsys):
    for src in (fifo(tmp_path), char_device(tmp_path, "zero", 5)):
        rc, out, err = run(["eval", "--path", str(src), "--json"], capsys, timeout=30)
        assert rc == 2 and out == ""
        one_line_error(err, str(src), "not a regular file")


@pytest.mark.parametrize("bad", [
    ["--height", "9"], ["--height", "tall"], ["--seed", "-1"], ["--payload", "S9"],
    ["--policy", "PIPE", "--controller", "policy"], ["--controller", "policy", "--policy",
                                                     "MISSING"],
])
def test_eval_checks_every_flag_before_creating_the_recording(tmp_path, capsys, bad,
                                                             straight):
    record = tmp_path / "r.session.jsonl"
    pipe = fifo(tmp_path)
    bad = [str(pipe) if b == "PIPE" else str(tmp_path / "no.pt") if b == "MISSING" else b
           for b in bad]
    rc, out, err = run(["eval", "--path", str(straight), "--record", str(record), *bad],
                       capsys, timeout=60)
    assert rc == 2 and out == ""
    one_line_error(err)
    if "--seed" in bad:
        assert "--seed" in err
    assert not record.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_eval_record_refuses_fifos_devices_the_input_and_existing_files(tmp_path, capsys,
                                                                       straight):
    path_copy = tmp_path / "p.csv"
    path_copy.write_bytes(straight.read_bytes())
    existing = tmp_path / "old.session.jsonl"
    existing.write_text("keep me\n")
    cases = [(fifo(tmp_path, "r.session.jsonl"), stat.S_ISFIFO, "FIFO"),
             (char_device(tmp_path, "d.session.jsonl"), stat.S_ISCHR, "device"),
             (path_copy, stat.S_ISREG, "input"),
             (existing, stat.S_ISREG, "exists")]
    for target, kind, word in cases:
        rc, out, err = run(["eval", "--path", str(path_copy), "--record", str(target)],
                           capsys, timeout=60)
        assert rc == 2 and out == "", (target, err)
        one_line_error(err, word)
        assert untouched(target, kind)
    assert existing.read_text() == "keep me\n"
    assert path_copy.read_bytes() == straight.read_bytes()
    rc, _, err = run(["eval", "--path", str(path_copy), "--record", str(path_copy),
                      "--force"], capsys)
    assert rc == 2 and path_copy.read_bytes() == straight.read_bytes()
    rc, _, err = run(["eval", "--path", str(path_copy), "--record", str(existing),
                      "--force", "--json"], capsys)
    assert rc == 0, err
    assert load_session(existing).complete


def test_eval_record_writes_the_format_its_name_asks_for(tmp_path, capsys, straight):
    mcap = tmp_path / "run.mcap"
    rc, out, err = run(["eval", "--path", str(straight), "--record", str(mcap), "--json"],
                       capsys)
    assert rc == 0, err
    assert json.loads(out)["completed"]
    assert mcap.read_bytes()[:5] == b"\x89MCAP"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]  # no temporary left
    rc, _, err = run(["eval", "--path", str(straight), "--record", str(tmp_path / "run.txt")],
                     capsys)
    assert rc == 2
    one_line_error(err, "run.txt", ".mcap")
    assert not (tmp_path / "run.txt").exists()


def test_eval_fails_with_its_own_status_when_the_physics_cannot_run(tmp_path, capsys):
    far = tmp_path / "far.csv"
    far.write_text("x,y\n" + "".join(f"{1e10 + 0.1 * i},0\n" for i in range(60)))
    record = tmp_path / "far.session.jsonl"
    rc, out, err = run(["eval", "--path", str(far), "--json", "--record", str(record)],
                       capsys)
    assert rc == EXIT_SIMULATION and out == ""
    one_line_error(err, "far.csv", "simulat")
    assert not record.exists()


def test_a_physics_failure_mid_run_stops_eval(straight):
    """The world's NaN check during a run (here: a world placed far away by hand) ends
    run_episode with SimulationFailed instead of metrics."""
    from app.cli import SimulationFailed
    from app.control.base import IdleController
    from app.evaluate import _run

    path = TrackedPath.from_file(straight)
    world = World(dataclasses.replace(sim_config_for(path), start=(1e10, 0.0, 0.0)))
    ep = Episode(world, path, IdleController(), TaskConfig.for_evaluation(path))
    with pytest.raises(SimulationFailed, match="physics failed"):
        _run(ep, path)


def _script_policy(tmp_path: Path, name: str, body: str) -> Path:
    """A TorchScript file whose forward is ``body`` (TorchScript compiles from a source
    file, so the module is written to tmp_path and imported from there)."""
    import importlib.util
    import warnings

    import torch

    stem = name.split(".")[0]
    src = tmp_path / f"policy_{stem}.py"
    src.write_text("import torch\n\n\nclass P(torch.nn.Module):\n"
                   f"    def forward(self, x: torch.Tensor):\n{body}\n")
    spec = importlib.util.spec_from_file_location(f"policy_{stem}", src)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    file = tmp_path / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(torch.jit.script(mod.P()), str(file))
    return file


def test_policies_that_misbehave_give_one_line_naming_the_file(tmp_path, capsys, straight):
    bodies = {
        "tuple.pt": "        return x[:, :5], x",
        "dict.pt": "        return {'a': x[:, :5]}",
        "raises.pt": "        raise RuntimeError('boom')",
        "raises_later.pt": ("        if bool(x.abs().sum() > 0):\n"
                            "            raise RuntimeError('boom later')\n"
                            "        return x[:, :5]"),
        "nan_later.pt": ("        if bool(x.abs().sum() > 0):\n"
                         "            return x[:, :5] * float('nan')\n"
                         "        return x[:, :5]"),
    }
    errors = {}
    for name, body in bodies.items():
        file = _script_policy(tmp_path, name, body)
        rc, out, err = run(["eval", "--path", str(straight), "--controller", "policy",
                            "--policy", str(file)], capsys)
        assert rc == 2 and out == "", (name, err)
        one_line_error(err, name)
        errors[name] = err
    assert "tuple" in errors["tuple.pt"] and "dict" in errors["dict.pt"]
    assert "boom later" in errors["raises_later.pt"] and "finite" in errors["nan_later.pt"]


def test_a_policy_file_picks_the_policy_controller(capsys, straight):
    """``eval --policy FILE`` runs that policy (not the default baseline beside it); naming
    another controller with it is a one-line error."""
    policy = str(ROOT / "policies" / "policy.pt")
    rc, out, err = run(["eval", "--path", str(straight), "--policy", policy, "--json"], capsys)
    assert rc == 0, err
    assert json.loads(out)["controller"] == "policy"
    rc, out, err = run(["eval", "--path", str(straight), "--controller", "baseline",
                        "--policy", policy], capsys)
    assert rc == 2 and out == ""
    one_line_error(err, "--policy", "--controller baseline")
    rc, out, err = run(["table", "--controller", "reactive", "--policy", policy], capsys)
    assert rc == 2 and out == ""
    one_line_error(err, "--policy", "--controller reactive")


@pytest.mark.parametrize("argv, words", [
    (["eval", "--payload", "S9", "--path", "STRAIGHT"], ["--payload", "S9"]),
    (["eval"], ["--path"]),
    (["eval", "--path", "STRAIGHT", "--seed", "-1"], ["--seed"]),
    (["export"], ["SESSION"]),
    (["table", "--bogus"], ["--bogus"]),
    (["bench", "--clients", "x"], ["--clients"]),
    (["serve", "--port", "eighty"], ["--port"]),
    (["train", "--no-such-flag"], ["--no-such-flag"]),
])
def test_argparse_errors_are_one_line(argv, words, capsys, straight):
    rc, out, err = run([str(straight) if a == "STRAIGHT" else a for a in argv], capsys)
    assert rc == 2 and out == ""
    one_line_error(err, *words)


def test_help_still_prints_the_usage(capsys):
    with pytest.raises(SystemExit) as exc:
        app_main(["eval", "--help"])
    assert exc.value.code == 0 and "usage:" in capsys.readouterr().out


# ------------------------------------------------------------------------------ serve
def test_a_busy_port_is_an_error(tmp_path, capsys, straight):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc, out, err = run(["serve", "--port", str(port), "--path", str(straight),
                            "--sessions-dir", str(tmp_path / "s"), "--paths-dir",
                            str(straight.parent)], capsys)
    assert rc == 2
    one_line_error(err, str(port), "in use")
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_close_the_recording(tmp_path, sig, straight):
    sessions = tmp_path / "sessions"
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--port", "0", "--path", str(straight),
         "--paths-dir", str(straight.parent), "--sessions-dir", str(sessions),
         "--policy", str(tmp_path / "none.pt")],
        cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    try:
        for _ in range(20):  # viser's banner first
            line = proc.stdout.readline()
            if "open http://127.0.0.1:" in line or not line:
                break
        assert "open http://127.0.0.1:" in line, (line, proc.stderr.read())
        time.sleep(0.5)
        proc.send_signal(sig)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    files = list(sessions.glob("*.session.jsonl"))
    assert len(files) == 1
    last = files[0].read_text().strip().splitlines()[-1]
    assert json.loads(last)["k"] == "end"
    assert load_session(files[0]).complete
