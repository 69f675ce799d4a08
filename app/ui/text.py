"""Text that reaches the browser.

viser renders Markdown with raw HTML enabled (script included), so every piece of text that
did not come from this code (a file name, an error message, a path's source, a policy's
path) goes through :func:`md` before it is put into Markdown. Notifications, labels and
dropdown options are plain text in the browser (React escapes them); they go through
:func:`plain` (one line, no control characters, bounded length).
"""

from __future__ import annotations

import re

from app.limits import TEXT_MAX_CHARS

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]+")
_HTML = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}
_MD_SPECIAL = set("\\`*_{}[]()#+-.!|~=:$^")


def plain(text: object, limit: int = TEXT_MAX_CHARS) -> str:
    """One line of plain text: control and bidi characters become spaces, runs of spaces
    one, at most ``limit`` characters (an ellipsis marks a cut)."""
    s = " ".join(_CONTROL.sub(" ", str(text)).split())
    return s if len(s) <= limit else s[: max(limit - 1, 0)] + "…"


def md(text: object, limit: int = TEXT_MAX_CHARS) -> str:
    """``text`` as literal Markdown: HTML characters as entities, Markdown punctuation
    backslash-escaped, one line (see :func:`plain`)."""
    out = []
    for ch in plain(text, limit):
        if ch in _HTML:
            out.append(_HTML[ch])
        elif ch in _MD_SPECIAL:
            out.append("\\" + ch)
        else:
            out.append(ch)
    return "".join(out)


__all__ = ["md", "plain"]
