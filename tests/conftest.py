"""Fixtures shared by the UI test files: a straight path and physics runners on it."""

from __future__ import annotations

import pytest

from app.paths import TrackedPath, straight
from app.ui.runner import SimRunner
from tests.support import FakeClock


@pytest.fixture()
def straight_path():
    return TrackedPath(straight(5.0), "straight")


@pytest.fixture()
def runner(straight_path, tmp_path):
    r = SimRunner(straight_path, policy_file=str(tmp_path / "missing.pt")).start()
    yield r
    r.stop()


@pytest.fixture()
def clocked_runner(straight_path, tmp_path):
    """A runner paced by a clock that only the test moves (see tests/support.py)."""
    clock = FakeClock()
    r = SimRunner(straight_path, policy_file=str(tmp_path / "missing.pt"), clock=clock).start()
    yield r, clock
    r.stop()
