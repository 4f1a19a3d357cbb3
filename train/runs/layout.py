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
#: the final policy and its observation statistics (SB3 and self-play runs)
MODEL_FILE, STATS_FILE = "model.zip", "vecnormalize.pkl"
#: the policy kept by the evaluations (SB3) or the selection (self-play), and its statistics
BEST_MODEL_FILE, BEST_STATS_FILE = "best_model.zip", "best_vecnormalize.pkl"
#: the policy a self-play run's selection kept, and the seeds it was kept on
BEST_FILE = "best.json"
#: a self-play run's frozen snapshots, ``snapshot_<k>.zip`` (+ ``.pkl``)
POOL_DIR = "pool"

#: what each kind of run writes into its folder: the only files ``--overwrite`` or a
#: failed start removes
ARTEFACTS: dict[str, tuple[str, ...]] = {
    "sb3": (RUN_FILE, MODEL_FILE, STATS_FILE, BEST_MODEL_FILE, BEST_STATS_FILE,
            "checkpoints", "monitor", "eval", "tb", "learning_curve.png", "policy.gif",
            "final_eval.json"),
    "rllib": (RUN_FILE, "checkpoints", "progress.csv", "learning_curve.png",
              "final_eval.json"),
    "selfplay": (POOL_DIR, MODEL_FILE, STATS_FILE, RUN_FILE),
}


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository when it lies inside it, else as given."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)
