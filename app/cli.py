"""Small pieces every command shares."""

from __future__ import annotations

import json


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def print_result(result: dict, as_json: bool) -> None:
    """One JSON object (``--json``) or ``key: value`` lines."""
    if as_json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
