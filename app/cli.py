"""Small pieces every command shares: one-line errors, exit statuses, signals.

Exit statuses: 0 done; 2 bad input (a flag, a file, a policy; one line on stderr); 3 the
run failed its task (``drive live``); 4 the simulation failed (``eval``: the physics blew
up, or the path lies outside the simulated world); 130 interrupted (Ctrl+C).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from collections.abc import Iterator

EXIT_BAD_INPUT = 2
EXIT_TASK_FAILED = 3
EXIT_SIMULATION_FAILED = 4
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class SimulationFailed(Exception):
    """The simulation could not run the episode (one line, exit status 4)."""


def one_line(message: object) -> str:
    return " ".join(str(message).split())


def fail(message: object, status: int = EXIT_BAD_INPUT) -> int:
    """Print ``error: message`` on one line to stderr; returns ``status``."""
    print(f"error: {one_line(message)}", file=sys.stderr)
    return status


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: a bad flag raises :class:`CliError` (the caller
    prints ``error: ...``, exit status 2); the usage is printed only for ``--help``."""

    def error(self, message: str):
        raise CliError(one_line(message))


@contextlib.contextmanager
def one_line_argparse() -> Iterator[None]:
    """Every argparse parser created inside raises :class:`CliError` instead of printing
    its usage (for commands whose parser is not a :class:`Parser`)."""
    original = argparse.ArgumentParser.error
    argparse.ArgumentParser.error = Parser.error  # type: ignore[method-assign]
    try:
        yield
    finally:
        argparse.ArgumentParser.error = original  # type: ignore[method-assign]


def seed_type(value: str) -> int:
    """``--seed``: an integer in 0..2**32-1 (numpy's seed range)."""
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {value!r}") from None
    if not 0 <= n < 2 ** 32:
        raise argparse.ArgumentTypeError(f"must be 0..{2 ** 32 - 1}, got {n}")
    return n


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def terminate_on_signals() -> Iterator[None]:
    """SIGTERM behaves like Ctrl+C (KeyboardInterrupt) inside: ``finally`` blocks run, so
    recordings are closed with their end line. Main thread only."""
    try:
        previous = signal.signal(signal.SIGTERM, _interrupt)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def print_result(result: dict, as_json: bool) -> None:
    """One JSON object (``--json``) or ``key: value`` lines."""
    if as_json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
