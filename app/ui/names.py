"""What people call the connected browsers: a random two-word name each, which its user
may change to a short name of their own.

"Client 3 has control" means nothing to the people in a room; "amber otter has control"
does, and someone who set their name to "Ana" is "Ana". A name is user text: it is checked
here (:func:`check_name`: a bounded length from :mod:`app.limits`, letters, digits,
spaces and a little punctuation, no markup, unique among the connected clients) and
escaped wherever it is shown (:func:`app.ui.text.md` in Markdown).
"""

from __future__ import annotations

import random
import re
import threading

from app.limits import CLIENT_NAME_MAX_CHARS
from app.ui.clients import client_label

ADJECTIVES = ("amber", "azure", "brisk", "calm", "coral", "crimson", "dusky", "eager",
              "fern", "gentle", "golden", "hazel", "indigo", "jade", "keen", "lively",
              "lunar", "mellow", "misty", "nimble", "olive", "plucky", "quiet", "rapid",
              "rosy", "sandy", "silver", "sunny", "swift", "teal", "tidy", "violet")
ANIMALS = ("otter", "heron", "lynx", "badger", "falcon", "gecko", "ibex", "koala",
           "lemur", "marten", "newt", "ocelot", "panda", "quail", "raven", "seal",
           "tapir", "urchin", "vole", "walrus", "yak", "zebra", "beaver", "crane",
           "dingo", "egret", "ferret", "gibbon", "hare", "impala", "jackal", "kiwi")
# Letters (any script), digits, spaces and - _ . ' : nothing that is markup anywhere.
_ALLOWED = re.compile(r"^[^\W_][\w .'\-]*$")


class BadName(ValueError):
    """A name that cannot be used (one line, shown to the user)."""


def check_name(text: object) -> str:
    """``text`` as a client name, or :class:`BadName` saying why not."""
    if not isinstance(text, str):
        raise BadName("name: not text")
    name = " ".join(text.split())
    if not name:
        raise BadName("name: empty")
    if len(name) > CLIENT_NAME_MAX_CHARS:
        raise BadName(f"name: at most {CLIENT_NAME_MAX_CHARS} characters "
                         f"(got {len(name)})")
    if not _ALLOWED.match(name):
        raise BadName("name: use letters, digits, spaces and - _ . ' only")
    return name


class ClientNames:
    """The name of every connected client (thread-safe: viser's callbacks and the UI
    thread both ask)."""

    def __init__(self, rng: random.Random | None = None):
        self._rng = rng or random.Random()
        self._names: dict[int, str] = {}
        self._lock = threading.Lock()

    def assign(self, cid: int) -> str:
        """A fresh random two-word name for a new client (unique while it is here)."""
        with self._lock:
            taken = {n.lower() for n in self._names.values()}
            for _ in range(100):
                name = f"{self._rng.choice(ADJECTIVES)} {self._rng.choice(ANIMALS)}"
                if name not in taken:
                    break
            else:  # over a thousand clients: numbered, still unique
                name = f"{name} {cid}"
            self._names[cid] = name
            return name

    def rename(self, cid: int, text: object) -> str:
        name = check_name(text)
        with self._lock:
            if cid not in self._names:
                raise BadName("name: this client is not connected")
            if any(n.lower() == name.lower() for c, n in self._names.items() if c != cid):
                raise BadName(f"name: {name!r} is taken by another client")
            self._names[cid] = name
            return name

    def forget(self, cid: int) -> None:
        with self._lock:
            self._names.pop(cid, None)

    def name(self, cid: int | None) -> str:
        """The client's name ("nobody" for None; "client N" once it has left, "teleop page N"
        for a teleop page)."""
        if cid is None:
            return "nobody"
        with self._lock:
            name = self._names.get(cid)
        return name if name is not None else client_label(cid)


__all__ = ["ClientNames", "BadName", "check_name", "ADJECTIVES", "ANIMALS"]
