"""High scores of the human player, kept in a JSON file in the user's data directory.

The file is ``<user data dir>/high_scores.json`` (``platformdirs.user_data_dir("drubble-gym")``,
e.g. ``~/.local/share/drubble-gym`` on Linux), never inside the package. It maps a table
name (the env id and, for the juggle env, the difficulty: ``"DrubbleJuggle-v0/hard"``) to a
list of entries, best first; each entry has the ``score`` the table is ranked by and
whatever else the game recorded (bounces, distance, ...).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

__all__ = ["HighScores", "default_scores_path"]

SCORES_FILE = "high_scores.json"
KEEP = 10  # entries kept per table


def default_scores_path() -> Path:
    """``high_scores.json`` in the user data directory of ``drubble-gym`` (platformdirs)."""
    try:
        import platformdirs
    except ImportError as e:  # pragma: no cover - platformdirs is in the play extra
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'platformdirs is not installed, run `pip install "drubble-gym[play]"`') from e
    return Path(platformdirs.user_data_dir("drubble-gym", appauthor=False)) / SCORES_FILE


class HighScores:
    """The high-score tables in one JSON file.

    Args:
        path: the file; ``None``: :func:`default_scores_path`. It is created (with its
            directory) on the first :meth:`add`. A missing file reads as no scores; a file
            that is not a high-score file raises ``ValueError``.
    """

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        self.path = Path(path) if path is not None else default_scores_path()
        self._tables: dict[str, list[dict[str, Any]]] = self._read()

    def _read(self) -> dict[str, list[dict[str, Any]]]:
        if not self.path.exists():
            return {}
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ValueError(f"{self.path} is not a high-score file (not JSON: {e})") from e
        if not isinstance(data, dict) or not all(
                isinstance(v, list) and all(isinstance(x, dict) and "score" in x for x in v)
                for v in data.values()):
            raise ValueError(f"{self.path} is not a high-score file: expected "
                             '{"table": [{"score": ..., ...}, ...]}')
        return data

    def table(self, name: str) -> list[dict[str, Any]]:
        """The entries of table ``name``, best first (a copy; empty if none)."""
        return [dict(e) for e in self._tables.get(name, [])]

    def best(self, name: str) -> float | None:
        """The best score of table ``name``, or None."""
        entries = self._tables.get(name)
        return float(entries[0]["score"]) if entries else None

    def add(self, name: str, score: float, **details: Any) -> int | None:
        """Add an entry and write the file; return its rank (0 = best) or None if it did
        not make the table's top ``KEEP``."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"table name must be a non-empty string, got {name!r}")
        if isinstance(score, bool) or not isinstance(score, (int, float)) \
                or not math.isfinite(score):
            raise ValueError(f"score must be a finite number, got {score!r}")
        entry = {"score": score, **details}
        entries = self._tables.setdefault(name, [])
        entries.append(entry)
        entries.sort(key=lambda e: -float(e["score"]))  # stable: ties keep the older first
        rank = next(i for i, e in enumerate(entries) if e is entry)
        del entries[KEEP:]
        self._write()
        return rank if rank < KEEP else None

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self._tables, indent=2, default=float), encoding="utf-8")
        tmp.replace(self.path)
