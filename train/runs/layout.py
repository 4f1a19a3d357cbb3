"""Where things are: the repository, and the file names of a run folder.

Paths that go into committed files (CSV, JSON, logs) are written relative to
:data:`REPO_ROOT` (:func:`repo_relative`), so a result does not record the machine
it was made on.
"""

from __future__ import annotations

from pathlib import Path

#: the repository's root folder (``train/`` lives in it)
REPO_ROOT = Path(__file__).resolve().parents[2]
#: the settings of every training entry (Zoo-style YAML, one file per algorithm)
HYPERPARAMS_DIR = REPO_ROOT / "train" / "hyperparams"
#: the committed benchmark CSVs and the ceiling (``leaderboard/``)
LEADERBOARD_DIR = REPO_ROOT / "leaderboard"

RUN_FILE = "run.json"
#: the policy a self-play run's selection kept, and the seeds it was kept on
BEST_FILE = "best.json"


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository when it lies inside it, else as given."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)
