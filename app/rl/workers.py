"""Worker processes for :class:`app.rl.env.VecPathEnv`: shared memory and a doorbell pipe.

Each worker owns a slice of the training worlds (a :class:`~app.rl.env.WorldBatch`). The
actions and every result live in shared arrays (``multiprocessing`` raw arrays, inherited at
spawn), so a step moves no pickled data: the main process writes the actions, rings each
worker's pipe with one byte, and waits; a worker reads its rows, steps, writes its rows and
answers with two bytes. Both sides only ever write tiny messages, so neither can block on a
full pipe.

Shutdown always ends: workers ignore SIGINT (the main process decides what Ctrl-C means and
closes them), leave when their pipe closes (the main process is gone), and every wait of the
main process also watches the workers' sentinels, so a worker that dies (killed, a segfault
in the physics) raises :class:`WorkerError` at once, naming the worker, and the others are
stopped. :meth:`WorkerPool.close` asks, then terminates, then kills.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import pickle
import signal
import time
import weakref
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from typing import NoReturn

import numpy as np

# Main -> worker.
_STEP, _RESET, _QUIT = b"s", b"r", b"q"
# Worker -> main: b"ok", or b"E" + a one-line message.
_OK, _ERR = b"ok", b"E"


class WorkerError(ChildProcessError):
    """A training worker died or failed; the message is one line and names the worker."""


class SharedBuffers:
    """The step's inputs and outputs for all worlds, in memory the workers share."""

    def __init__(self, num_envs: int, dims: dict[str, int], num_workers: int):
        n = num_envs
        self.spec = {"actions": ((n, dims["actions"]), ctypes.c_double),
                     "obs": ((n, dims["obs"]), ctypes.c_double),
                     "critic": ((n, dims["critic"]), ctypes.c_double),
                     "reward": ((n,), ctypes.c_double),
                     "done": ((n,), ctypes.c_bool),
                     "timeout": ((n,), ctypes.c_bool),
                     # the record of each episode that ended on this step (where done)
                     "episode": ((n, dims["episode"]), ctypes.c_double),
                     "busy": ((num_workers,), ctypes.c_double),  # s spent stepping
                     "cpu": ((num_workers,), ctypes.c_double)}  # process CPU s, per worker
        self.raw = {k: mp.RawArray(ct, int(np.prod(shape))) for k, (shape, ct) in
                    self.spec.items()}

    def arrays(self) -> dict[str, np.ndarray]:
        """numpy views of the shared memory (call again in each process)."""
        out = {}
        for k, (shape, ct) in self.spec.items():
            dtype = np.bool_ if ct is ctypes.c_bool else np.float64
            out[k] = np.frombuffer(self.raw[k], dtype=dtype).reshape(shape)
        return out


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def worker_main(conn: Connection, job, buffers: SharedBuffers, index: int) -> None:
    """A worker's loop: build its batch, then answer step/reset doorbells until told to quit
    or its pipe closes. Errors go back as one line; the worker then exits.

    ``job`` is the pickled ``(make_batch, config, env_ids)`` in shared memory: the spawn
    payload that the main process writes into the child's pipe stays small. (CPython writes
    it while still holding the pipe's read end itself; a payload over the pipe's 64 KiB, such
    as the training paths, blocks the main process for ever if the child dies first.)"""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        make_batch, config, ids = pickle.loads(bytes(job))
        a = buffers.arrays()
        batch = make_batch(config, ids)
        conn.send_bytes(_OK)
        while True:
            try:
                cmd = conn.recv_bytes()
            except (EOFError, OSError):
                return  # the main process is gone
            if cmd == _QUIT:
                return
            t0 = time.perf_counter()
            if cmd == _STEP:
                obs, critic, rew, done, timeout, ended = batch.step(a["actions"][ids])
                a["reward"][ids], a["done"][ids], a["timeout"][ids] = rew, done, timeout
                a["episode"][ids[done]] = ended
            else:
                obs, critic = batch.reset_all()
            a["obs"][ids], a["critic"][ids] = obs, critic
            a["busy"][index] += time.perf_counter() - t0
            a["cpu"][index] = time.process_time()
            conn.send_bytes(_OK)
    except Exception as exc:  # noqa: BLE001 - reported to the main process as one line
        try:
            conn.send_bytes(_ERR + _one_line(exc).encode())
        except OSError:
            pass
    finally:
        conn.close()


class WorkerPool:
    """Worker processes stepping slices of a batch of worlds through :class:`SharedBuffers`.

    ``timeout`` bounds one step or reset (generous: a reset rebuilds nothing but is slower
    than a step); past it the pool is closed and :class:`WorkerError` raised.
    """

    def __init__(self, make_batch: Callable, config, slices: list[np.ndarray],
                 dims: dict[str, int], timeout: float = 300.0):
        self.slices = slices
        self.timeout = timeout
        num_envs = sum(len(s) for s in slices)
        self.buffers = SharedBuffers(num_envs, dims, len(slices))
        self.arrays = self.buffers.arrays()
        ctx = mp.get_context("spawn")
        self._conns: list[Connection] = []
        self._procs: list = []
        for k, ids in enumerate(slices):
            blob = pickle.dumps((make_batch, config, np.asarray(ids)))
            job = mp.RawArray(ctypes.c_char, len(blob))
            job.raw = blob
            parent, child = ctx.Pipe()
            p = ctx.Process(target=worker_main, name=f"train-worker-{k}", daemon=True,
                            args=(child, job, self.buffers, k))
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        self._finalizer = weakref.finalize(self, _shutdown, self._conns, self._procs)
        try:
            self._gather("start")
        except BaseException:
            self.close()
            raise

    # -------------------------------------------------------------------------- stepping
    def step(self, actions: np.ndarray) -> None:
        """Step every worker with ``actions`` (num_envs, act_dim); results in ``arrays``."""
        self.arrays["actions"][:] = actions
        self._ring(_STEP, "step")

    def reset(self) -> None:
        self._ring(_RESET, "reset")

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    def busy_seconds(self) -> np.ndarray:
        """Seconds each worker has spent stepping or resetting (for the bench)."""
        return self.arrays["busy"].copy()

    def cpu_seconds(self) -> np.ndarray:
        """Each worker's process CPU time at its last answer (for the bench)."""
        return self.arrays["cpu"].copy()

    def _ring(self, cmd: bytes, what: str) -> None:
        try:
            for k, conn in enumerate(self._conns):
                try:
                    conn.send_bytes(cmd)
                except OSError:
                    self._fail(k, what)
            self._gather(what)
        except BaseException:
            self.close()  # Ctrl-C mid-step or a failure: no half-stepped pool survives
            raise

    def _gather(self, what: str) -> None:
        """Wait for every worker's answer, watching for deaths and the timeout."""
        if not self._procs:
            raise WorkerError(f"training workers: {what} after close()")
        pending = dict(enumerate(self._conns))
        deadline = time.monotonic() + self.timeout
        while pending:
            left = deadline - time.monotonic()
            if left <= 0:
                k = min(pending)
                self.close()
                raise WorkerError(f"training worker {k}: no answer to {what} in "
                                  f"{self.timeout:.0f} s; workers stopped")
            owner: dict = {self._procs[k].sentinel: k for k in pending}
            owner.update({c: k for k, c in pending.items()})
            for ready in wait(list(owner), timeout=left):
                k = owner[ready]
                if k not in pending:
                    continue
                if ready is not pending[k] and not pending[k].poll():
                    self._fail(k, what)  # died without a word (killed, a segfault)
                try:
                    msg = pending[k].recv_bytes()
                except (EOFError, OSError):
                    self._fail(k, what)
                if msg != _OK:
                    text = msg[len(_ERR):].decode(errors="replace")
                    self.close()
                    raise WorkerError(f"training worker {k} failed during {what}: {text}")
                del pending[k]

    def _fail(self, k: int, what: str) -> NoReturn:
        p = self._procs[k]
        p.join(timeout=1.0)
        code = p.exitcode
        how = (f"was killed by signal {-code}" if code is not None and code < 0 else
               f"exited with status {code}" if code is not None else "stopped answering")
        self.close()
        raise WorkerError(f"training worker {k} (pid {p.pid}) {how} during {what}; "
                          f"workers stopped")

    # -------------------------------------------------------------------------- shutdown
    def close(self) -> None:
        """Stop every worker; returns promptly whatever state they are in."""
        self._finalizer()
        self._conns, self._procs = [], []


def _shutdown(conns: list[Connection], procs: list, grace: float = 3.0) -> None:
    """Ask, then terminate, then kill; never blocks for long (a finaliser, also at exit)."""
    for conn in conns:
        try:
            conn.send_bytes(_QUIT)
        except OSError:
            pass
    deadline = time.monotonic() + grace
    for p in procs:
        p.join(timeout=max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.terminate()
            p.join(timeout=1.0)
        if p.is_alive():
            p.kill()
            p.join(timeout=1.0)
    for conn in conns:
        conn.close()
