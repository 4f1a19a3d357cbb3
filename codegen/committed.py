"""How a committed generated module compares with a fresh generation (for ``--check``)."""

from __future__ import annotations

import difflib
from pathlib import Path

#: lines of the unified diff shown at most
MAX_DIFF_LINES = 200


def staleness(target: Path, source: str, command: str) -> tuple[str, str] | None:
    """None when ``target`` holds exactly ``source``; otherwise ``(diff, message)``:
    the unified diff from the committed file to the regenerated one (at most
    ``MAX_DIFF_LINES`` lines) and the line telling the user to run ``command``."""
    current = target.read_text() if target.exists() else ""
    if current == source:
        return None
    diff = difflib.unified_diff(current.splitlines(keepends=True),
                                source.splitlines(keepends=True),
                                fromfile=f"{target} (committed)",
                                tofile=f"{target} (regenerated)", n=1)
    return ("".join(list(diff)[:MAX_DIFF_LINES]),
            f"{target} is out of date: run `{command}` and commit the result")
