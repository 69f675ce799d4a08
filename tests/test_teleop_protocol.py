"""Issue 13, the teleop page's messages checked on the server (app.ui.teleop_protocol): what
a page (or anyone with a websocket) may send, and what it is told. No server here; the
page and its websocket against a real server are in test_teleop_page.py."""

from __future__ import annotations

import dataclasses
import json

import pytest

from app.paths import TrackedPath, straight
from app.ui.clients import client_label
from app.ui.runner import SimRunner
from app.ui.teleop import FOLLOWER_MODES
from app.ui.teleop_link import teleop_url
from app.ui.teleop_protocol import (
    FIELDS,
    MAX_MESSAGE_CHARS,
    ProtocolError,
    error_message,
    parse,
    state_message,
)


def msg(**fields) -> str:
    return json.dumps(fields)


def test_a_drive_is_clamped_to_the_stick_range():
    c = parse(msg(type="drive", forward=0.5, turn=-0.25))
    assert (c.kind, c.forward, c.turn, c.moving) == ("drive", 0.5, -0.25, True)
    c = parse(msg(type="drive", forward=1e308, turn=-7))  # huge: clamped, not refused
    assert (c.forward, c.turn) == (1.0, -1.0)
    c = parse(msg(type="drive", forward=10 ** 30, turn=0))  # an integer is a number too
    assert c.forward == 1.0 and c.turn == 0.0
    assert not parse(msg(type="drive", forward=0, turn=0.0)).moving


@pytest.mark.parametrize("raw, why", [
    ('{"type": "drive", "forward": NaN, "turn": 0}', "finite"),
    ('{"type": "drive", "forward": Infinity, "turn": 0}', "finite"),
    ('{"type": "drive", "forward": 0, "turn": -Infinity}', "finite"),
    ('{"type": "drive", "forward": 1e400, "turn": 0}', "finite"),  # overflows to inf
    ('{"type": "drive", "forward": 1' + "0" * 400 + ', "turn": 0}', "finite"),  # int > float
    (msg(type="drive", forward="1", turn=0), "must be a number"),
    (msg(type="drive", forward=True, turn=0), "must be a number"),
    (msg(type="drive", forward=None, turn=0), "must be a number"),
    (msg(type="drive", forward=[1], turn=0), "must be a number"),
    (msg(type="drive", forward=1), "missing turn"),
    (msg(type="drive", forward=1, turn=0, hold=True), "unknown field hold"),
    (msg(type="stop", now=1), "unknown field now"),
    (msg(type="teleport", x=1), "unknown message type"),
    (msg(forward=1, turn=0), "unknown message type"),
    (msg(type=["drive"]), "unknown message type"),
    (msg(type="mode", mode="policy"), "not one of the choices"),  # the page picks Manual only
    (msg(type="mode", mode=1), "not one of the choices"),
    (msg(type="follower", mode="leader"), "not one of the choices"),
    ("not json", "not JSON"),
    ("", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('"drive"', "JSON object"),
    ("[" * 100 + "]" * 100, "JSON object"),
    (b'{"type": "stop"}', "binary"),
    (None, "binary"),
    (msg(type="stop", pad="x" * MAX_MESSAGE_CHARS), "too long"),
])
def test_bad_messages_are_refused_with_one_line(raw, why):
    with pytest.raises(ProtocolError) as err:
        parse(raw)
    text = str(err.value)
    assert why in text and "\n" not in text and len(text) < 200


def test_every_type_and_the_servers_own_choices():
    assert parse(msg(type="release")).kind == "release"
    assert parse(msg(type="stop")).kind == "stop"
    assert parse(msg(type="take")).kind == "take"
    assert parse(msg(type="mode", mode="manual")).mode == "manual"
    for mode in FOLLOWER_MODES:
        assert parse(msg(type="follower", mode=mode)).mode == mode
    assert set(FIELDS) == {"drive", "release", "stop", "take", "mode", "follower"}
    # what a page sends back unknown is named, bounded and on one line
    with pytest.raises(ProtocolError) as err:
        parse(msg(type="x" * 300 + "\n<b>"))
    assert "\n" not in str(err.value) and len(str(err.value)) < 200


def test_state_and_error_messages_are_strict_json(tmp_path):
    runner = SimRunner(TrackedPath(straight(5.0), "straight"),
                       policy_file=str(tmp_path / "missing.pt"))
    snap = runner.snapshot
    bad = dataclasses.replace(snap, time=float("nan"), ego_twist=(float("inf"), 0.1),
                              pause_reason="line one\nline <two>")

    def strict(text):  # what the browser's JSON.parse accepts: no NaN or Infinity
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))

    s = strict(state_message(bad, you="teleop page 1", role="driver", in_control=False,
                             owner="client 0", may_take=True))
    assert s["type"] == "state" and s["time"] == 0.0 and s["twist"] == [0.0, 0.1]
    assert s["pause_reason"] == "line one line <two>"  # one line; the page shows it as text
    assert s["follower_modes"] == list(FOLLOWER_MODES) and s["max_v"] == pytest.approx(0.3)
    e = strict(error_message("a\nb" * 200))
    assert e["type"] == "error" and "\n" not in e["text"] and len(e["text"]) <= 200


def test_client_labels_and_the_page_url():
    assert client_label(0) == "client 0" and client_label(-2) == "teleop page 2"
    assert client_label(None) == "nobody"
    assert teleop_url("http://127.0.0.1:8080") == "http://127.0.0.1:8080/teleop"
    assert teleop_url("http://10.0.0.5:8080/?token=abc") == \
        "http://10.0.0.5:8080/teleop?token=abc"


def test_the_page_ships_with_the_package():
    """pyproject's package data names every file the page needs (a wheel has no others)."""
    import fnmatch
    import tomllib

    from app.ui.teleop_link import FILES, STATIC

    root = STATIC.parents[2]
    globs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["app.ui"]
    for name, _mime in FILES.values():
        assert (STATIC / name).is_file()
        assert any(fnmatch.fnmatch(f"static/{name}", g) for g in globs), name
