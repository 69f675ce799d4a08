"""What the panel says is true now: no text outlives what it was about (an ended run's
reason after Reset, a one-off message for the whole run, a bump "1.5 m ahead" that is at
the path's end, the default S1 as "custom", the old path's bumps), Apply payload applies
what the form shows, keys do not end a demo, and clients have names people recognise
(random two words, or a short name of their own, checked and escaped)."""

from __future__ import annotations

import random
from types import SimpleNamespace

import pytest

from app.episode import S1_MASS_RANGE
from app.limits import CLIENT_NAME_MAX_CHARS
from app.model.scene import PAYLOADS
from app.paths import TrackedPath, straight
from app.ui import readouts
from app.ui.names import ADJECTIVES, ANIMALS, BadName, ClientNames, check_name
from app.ui.runner import MESSAGE_SECONDS, SimRunner
from app.ui.text import md
from tests.support import FakeClock, advance_runner, run_until, wait_for
from tests.test_ui import _app, connect, ev


@pytest.fixture()
def ui_app(tmp_path):
    a = _app(tmp_path)
    yield a
    a.stop()


@pytest.fixture()
def clocked_ui_app(tmp_path):
    clock = FakeClock()
    a = _app(tmp_path, clock=clock)
    yield a, clock
    a.stop()


@pytest.fixture()
def short_runner(tmp_path):
    clock = FakeClock()
    r = SimRunner(TrackedPath(straight(2.0), "short"), policy_file=str(tmp_path / "no.pt"),
                  clock=clock, mode="baseline").start()
    yield r, clock
    r.stop()


def test_reset_after_the_end_forgets_the_old_run(short_runner):
    runner, clock = short_runner
    runner.play().result(5)
    run_until(runner, clock, lambda: not runner.snapshot.running, limit=30.0,
              what="the end of the path", chunk=0.1)
    assert runner.snapshot.pause_reason.startswith("Reached the end of the path at t=")
    assert "Reached the end" in readouts._status(runner.snapshot)
    runner.reset().result(5)
    snap = runner.snapshot
    assert snap.pause_reason == "Press Play to start" and snap.time == 0.0
    assert "Reached" not in readouts._status(snap)


def test_a_message_stays_up_for_a_few_seconds_not_the_whole_run(short_runner):
    runner, clock = short_runner
    runner.reset().result(5)
    runner.play().result(5)
    assert runner.snapshot.message == "Reset to the start of the path"
    assert "Reset to the start" in readouts._status(runner.snapshot)
    advance_runner(runner, clock, MESSAGE_SECONDS - 1.0)
    assert runner.snapshot.message == "Reset to the start of the path"
    advance_runner(runner, clock, 2.0)
    wait_for(lambda: runner.snapshot.message == "", what="the message to expire")
    assert "Reset" not in readouts._status(runner.snapshot)
    # A message while paused expires the same way (the loop ticks while paused).
    runner.pause().result(5)
    runner.add_bump_ahead(1.0).result(5)
    assert runner.snapshot.message.startswith("Bump 0:")
    clock.advance(MESSAGE_SECONDS + 0.5)
    wait_for(lambda: runner.snapshot.message == "", what="the paused message to expire")


def test_a_bump_clamped_to_the_path_end_says_where_it_is(short_runner):
    runner, clock = short_runner
    runner.add_bump_ahead(1.5).result(5)
    assert runner.snapshot.message == "Bump 0: 3.0 cm, 1.5 m ahead"
    runner.add_bump_ahead(5.0).result(5)
    snap = runner.snapshot
    assert snap.message == "Bump 1: 3.0 cm at the end of the path, 2.0 m ahead"
    _, x, y, *_ = snap.bumps[1]
    assert (x, y) == pytest.approx(tuple(snap.path.points[-1]), abs=1e-6)


def test_a_new_path_clears_the_old_paths_bumps(short_runner):
    runner, clock = short_runner
    runner.add_bump_ahead(1.0).result(5)
    runner.add_bump(0.5, 0.0).result(5)
    assert len(runner.snapshot.bumps) == 2
    runner.set_path(TrackedPath(straight(3.0), "other")).result(5)
    snap = runner.snapshot
    assert snap.bumps == () and not runner.world.bumps
    assert snap.message == "Path: other (its 2 bumps cleared)"
    runner.set_path(TrackedPath(straight(2.0), "again")).result(5)
    assert runner.snapshot.message == "Path: again"


def test_default_s1_shows_as_s1_with_its_real_mass_and_apply_applies_edits(ui_app):
    app = ui_app
    c1, cid = connect(app, 0)
    try:
        panel = app.panels[cid]
        notes = []
        panel.notify = lambda title, body, color="red": notes.append((title, body))
        snap = app.runner.snapshot
        assert S1_MASS_RANGE[0] <= snap.payload_mass <= S1_MASS_RANGE[1]
        assert snap.payload_mass != PAYLOADS["S1"].mass  # randomised
        wait_for(lambda: panel.payload_mass.value == pytest.approx(round(snap.payload_mass, 3)),
                 what="the real mass in the form")
        assert panel.payload_dd.value == "S1"
        # An edited mass with "S1" still picked: applied, and the note says it is custom.
        panel.payload_mass.value = 4.0
        panel._guard(panel._on_payload, ("payload",))(ev(cid))
        snap = app.runner.snapshot
        assert snap.payload_mass == pytest.approx(4.0)
        assert notes[-1] == ("Payload", "size or mass differ from S1's: applied as a custom "
                                        "payload")
        wait_for(lambda: panel.payload_dd.value == "custom", what="custom in the form")
        assert "custom" in snap.message and "4.00 kg" in snap.message
        # Picking S2 fills in S2's size and mass; Apply makes it S2.
        panel._guard(panel._on_payload_choice)(ev(cid, "S2"))
        assert tuple(panel.payload_size.value) == pytest.approx(PAYLOADS["S2"].size)
        assert panel.payload_mass.value == pytest.approx(PAYLOADS["S2"].mass)
        panel._guard(panel._on_payload, ("payload",))(ev(cid))
        snap = app.runner.snapshot
        assert snap.payload_size == pytest.approx(PAYLOADS["S2"].size)
        assert snap.payload_name == "S2" and snap.message == "Payload S2, 2.00 kg"
        wait_for(lambda: panel.payload_dd.value == "S2", what="S2 in the form")
        # A choice that is not one of the form's is refused.
        panel._guard(panel._on_payload_choice)(ev(cid, "S9"))
        assert notes[-1][0] == "Not done"
    finally:
        c1.stop()


def test_keys_do_not_end_a_demo_unless_manual_is_chosen(clocked_ui_app):
    app, clock = clocked_ui_app
    runner = app.runner
    c1, cid = connect(app, 0)
    try:
        panel = app.panels[cid]
        notes = []
        panel.notify = lambda title, body, color="red": notes.append(title)
        panel._guard(panel.demo._on_demo)(SimpleNamespace(client_id=cid))  # unchecked: off
        assert not app.demo.on
        panel.demo.demo_cb.value = True
        panel._guard(panel.demo._on_demo)(SimpleNamespace(client_id=cid))
        assert app.demo.on and runner.snapshot.running and runner.snapshot.mode == "baseline"
        drive = panel._guard(lambda c, e: panel._drive(c, 1.0, 0.0))  # the W key's callback
        for _ in range(5):
            drive(SimpleNamespace(client_id=cid))
        runner.call(lambda r: None)
        snap = runner.snapshot
        assert snap.mode == "baseline" and snap.teleop_stick == (0.0, 0.0)
        assert notes == ["Demo mode"]  # said once, not once per key repeat
        app.actions.set_mode(cid, "manual")  # on purpose: now the keys drive
        drive(SimpleNamespace(client_id=cid))
        wait_for(lambda: runner.snapshot.teleop_stick == (1.0, 0.0), what="driving")
        assert app.demo.on
        # A viewer cannot turn the demo off.
        c2, other = connect(app, 1)
        try:
            panel2 = app.panels[other]
            panel2.demo.demo_cb.value = False
            panel2._guard(panel2.demo._on_demo, ("demo_on",))(SimpleNamespace(client_id=other))
            assert app.demo.on
        finally:
            c2.stop()
    finally:
        c1.stop()


# ------------------------------------------------------------------------------- names
def test_client_names_random_and_checked():
    names = ClientNames(random.Random(1))
    given = [names.assign(cid) for cid in range(40)]
    for name in given:
        adjective, animal = name.split(" ")[:2]
        assert adjective in ADJECTIVES and animal in ANIMALS
    assert len({n.lower() for n in given}) == 40  # unique among the connected
    assert names.rename(3, "  Ana   López ") == "Ana López" and names.name(3) == "Ana López"
    assert names.rename(4, "O'Brien-2") == "O'Brien-2"
    for bad, why in (("x" * (CLIENT_NAME_MAX_CHARS + 1), "at most"),
                     ("<b>boss</b>", "letters, digits"), ("a\u202eb", "letters, digits"),
                     ("", "empty"), ("   ", "empty"), (None, "not text"),
                     ("ana lópez", "taken"), ("*bold*", "letters, digits")):
        with pytest.raises(BadName, match=why):
            names.rename(5, bad)
    assert names.name(5) == given[5]  # a refused name changes nothing
    assert check_name("x" * CLIENT_NAME_MAX_CHARS) == "x" * CLIENT_NAME_MAX_CHARS
    names.forget(3)
    assert names.name(3) == "client 3" and names.name(None) == "nobody"


def test_panels_show_names_and_a_user_can_rename(ui_app):
    app = ui_app
    c1, first = connect(app, 0)
    c2, second = connect(app, 1)
    try:
        p1, p2 = app.panels[first], app.panels[second]
        n1 = app.names.name(first)
        assert p1.demo.name_txt.value == n1
        wait_for(lambda: f"**{md(n1)}** has control" in p2.lock_md.content,
                 what="the watcher to see the driver's name")
        assert "Client" not in p2.lock_md.content
        notes = []
        p1.notify = lambda title, body, color="red": notes.append((title, body))
        p1.demo.rename("<script>alert(1)</script>")
        assert notes[-1][0] == "Name not changed" and app.names.name(first) == n1
        assert p1.demo.name_txt.value == n1  # the field is put back
        p1.demo.rename("y" * 40)
        assert "at most" in notes[-1][1] and app.names.name(first) == n1
        p1.demo.rename("Dr. O'Neil")
        assert app.names.name(first) == "Dr. O'Neil"
        wait_for(lambda: "**Dr\\. O&#39;Neil** has control" in p2.lock_md.content,
                 what="the new name, escaped")
        wait_for(lambda: "You are **Dr\\. O&#39;Neil**" in p1.lock_md.content,
                 what="the driver's own line")
    finally:
        c2.stop()
        c1.stop()
