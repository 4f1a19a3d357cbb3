"""Where things are: the repository, and the file names of a run folder (those that
``drubble_gym`` reads come from ``drubble_gym.controllers.run_files``).

Paths that go into committed files (CSV, JSON, logs) are written relative to
:data:`REPO_ROOT` (:func:`repo_relative`), so a result does not record the machine
it was made on.
"""

from __future__ import annotations

from pathlib import Path

from drubble_gym.controllers.run_files import MODEL_FILES, POLICY_FILES, RUN_FILE, STATS_FILES

#: the repository's root folder (``train/`` lives in it)
REPO_ROOT = Path(__file__).resolve().parents[2]
#: the settings of every training entry (Zoo-style YAML, one file per algorithm)
HYPERPARAMS_DIR = REPO_ROOT / "train" / "hyperparams"
#: the committed benchmark CSVs and the ceiling (``leaderboard/``)
LEADERBOARD_DIR = REPO_ROOT / "leaderboard"

#: the final policy, its observation statistics and its portable export (SB3 and
#: self-play runs); the best: kept by the evaluations (SB3) or the selection (self-play)
MODEL_FILE, STATS_FILE, POLICY_FILE = (MODEL_FILES["final"], STATS_FILES["final"],
                                       POLICY_FILES["final"])
BEST_MODEL_FILE, BEST_STATS_FILE, BEST_POLICY_FILE = (MODEL_FILES["best"], STATS_FILES["best"],
                                                      POLICY_FILES["best"])
#: the policy a self-play run's selection kept, and the seeds it was kept on
BEST_FILE = "best.json"
#: a self-play run's frozen snapshots, ``snapshot_<k>.zip`` (+ ``.pkl``)
POOL_DIR = "pool"
#: a two-player run's benchmark: its table (Volley's whole games, Double's pairs), its
#: figures and Volley's Elo plot
GAMES_FILE, GAMES_JSON_FILE, GAMES_ELO_FILE = "games.md", "games.json", "games_elo.png"

#: what each kind of run writes into its folder: the only files ``--overwrite`` or a
#: failed start removes
ARTEFACTS: dict[str, tuple[str, ...]] = {
    "sb3": (RUN_FILE, MODEL_FILE, STATS_FILE, BEST_MODEL_FILE, BEST_STATS_FILE, POLICY_FILE,
            BEST_POLICY_FILE, "checkpoints", "monitor", "eval", "tb", "learning_curve.png",
            "policy.gif", "final_eval.json"),
    "rllib": (RUN_FILE, "checkpoints", "progress.csv", "evaluations.csv",
              "learning_curve.png", "final_eval.json", POLICY_FILE),
    "rllib-league": (RUN_FILE, "checkpoints", "progress.csv", "final_eval.json", GAMES_FILE),
    "selfplay": (POOL_DIR, MODEL_FILE, STATS_FILE, RUN_FILE, POLICY_FILE, GAMES_FILE,
                 GAMES_JSON_FILE, GAMES_ELO_FILE),
}


def run_folder_name(env_id: str, entry: str | None = None, backend: str = "sb3") -> str:
    """The default run folder's name under ``runs/`` of an env's entry: ``<env id>`` for
    the default entry, ``<env id>-<entry>`` for another (``python -m train --entry``);
    ``rllib-`` before it for the RLlib backend's (``--backend rllib``)."""
    if backend not in ("sb3", "rllib"):
        raise ValueError(f"backend must be 'sb3' or 'rllib', not {backend!r}")
    name = env_id if entry is None else f"{env_id}-{entry}"
    return name if backend == "sb3" else f"rllib-{name}"


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository when it lies inside it, else as given."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(REPO_ROOT))
    except ValueError:
        return str(path)
