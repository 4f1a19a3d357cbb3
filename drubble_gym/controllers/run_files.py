"""The file names of a training run's folder: the one place they are written down.

``drubble_gym`` reads run folders (a trained policy as an opponent, a partner, a
benchmark row) without the repository's ``train`` package, so the names live
here and ``train.runs.layout`` takes them from this module. Each maps ``which``
(``"final"`` or ``"best"``) to a file: the SB3 model, its ``VecNormalize``
statistics and its portable numpy export. :func:`normalizes_observations` is the
one reader of ``run.json``'s ``normalize``.

:data:`ALGORITHMS` is the one registry of the algorithms a run is trained with
(``run.json``'s ``algo``, ``python -m train --algo``): each name's class, which
loads the run's model (:func:`algorithm_class`).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["ALGORITHMS", "DEFAULT_ALGORITHM", "MODEL_FILES", "POLICY_FILES", "RUN_FILE",
           "STATS_FILES", "algorithm_class", "algorithm_name", "check_which",
           "fixed_observation", "normalizes_observations", "observation_history",
           "run_algorithm"]

#: the algorithms a run may be trained with, by the name ``run.json`` records, and each
#: one's class as ``"module:Class"``: Stable-Baselines3's four, and sb3-contrib's
#: ``RecurrentPPO`` (an LSTM policy, ``MlpLstmPolicy``) under the RL Baselines3 Zoo's name
ALGORITHMS = {
    "ppo": "stable_baselines3:PPO",
    "a2c": "stable_baselines3:A2C",
    "sac": "stable_baselines3:SAC",
    "td3": "stable_baselines3:TD3",
    "ppo_lstm": "sb3_contrib:RecurrentPPO",
}
#: the algorithm of a run whose ``run.json`` names none (runs from before ``--algo``)
DEFAULT_ALGORITHM = "ppo"

#: the run's record: env id, algorithm, hyperparameters, progress
RUN_FILE = "run.json"
MODEL_FILES = {"final": "model.zip", "best": "best_model.zip"}
STATS_FILES = {"final": "vecnormalize.pkl", "best": "best_vecnormalize.pkl"}
POLICY_FILES = {"final": "policy.npz", "best": "best_policy.npz"}


def check_which(which: str) -> str:
    """``which`` when it names a run's policy (final or best), else ``ValueError``."""
    if which not in MODEL_FILES:
        raise ValueError(f"which must be 'final' or 'best', not {which!r}")
    return which


def algorithm_name(algo: str) -> str:
    """The :data:`ALGORITHMS` name of ``algo``: a name there, or its class's name in any
    case (``"PPO"``, ``"RecurrentPPO"``); ``ValueError`` for anything else."""
    if isinstance(algo, str):
        if algo in ALGORITHMS:
            return algo
        for name, target in ALGORITHMS.items():
            if target.split(":")[1].lower() == algo.lower():
                return name
    raise ValueError(f"unknown algorithm {algo!r}; use one of {', '.join(ALGORITHMS)}")


def algorithm_class(algo: str) -> Any:
    """The class of ``algo`` (:func:`algorithm_name`); ``ImportError`` naming the package
    to install when its module is missing (sb3-contrib for ``ppo_lstm``)."""
    module, cls = ALGORITHMS[algorithm_name(algo)].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except ModuleNotFoundError as exc:
        package = module.replace("_", "-")
        raise ImportError(f"the algorithm {algo!r} needs the package {package} "
                          f"(pip install {package}): {exc}") from exc


def run_algorithm(run: dict) -> str:
    """The :data:`ALGORITHMS` name of a run's algorithm (``run.json``'s ``algo`` as a dict,
    a name or a class name such as a self-play run's ``PPO``; ``ppo`` when absent);
    ``ValueError`` for any other."""
    algo = run.get("algo", DEFAULT_ALGORITHM)
    try:
        return algorithm_name(algo)
    except ValueError:
        raise ValueError(f"run.json names an unknown algorithm {algo!r}") from None


def normalizes_observations(run: dict) -> bool:
    """Whether the run (its ``run.json`` as a dict) trained on normalized observations.

    ``hyperparams.normalize`` as ``train.sb3.config.normalize_kwargs`` turns it into
    ``VecNormalize`` arguments: a mapping normalizes observations unless its
    ``norm_obs`` is false (SB3's default is True, so ``{}`` and ``{"norm_reward":
    True}`` do); anything else when it is truthy (``True``). False without
    ``normalize``, for ``False``/``None`` and for a reward-only ``{"norm_obs": False}``.
    A run for which this is True cannot act without its ``VecNormalize`` statistics;
    any other run's policy can.
    """
    norm = (run.get("hyperparams") or {}).get("normalize", False)
    if isinstance(norm, dict):
        return bool(norm.get("norm_obs", True))
    return bool(norm)


def fixed_observation(run: dict) -> dict[int, float]:
    """The observation entries a run's policy is shown at fixed values, by index: a
    ``DrubbleVolley-v0`` run trained on one-point games (``points_to_win`` 1) only ever
    saw the score 0 : 0, so its policy plays every point of a whole game as a first
    point, with the score entries held at 0 (any other score would reach its network far
    outside what it was trained on). Empty for every other run."""
    from ..volley_layout import SCORE_OTHER, SCORE_OWN, VOLLEY_ID

    hyper = run.get("hyperparams") or {}
    env_kwargs = hyper.get("env_kwargs") or run.get("env_kwargs") or {}
    if run.get("env_id") != VOLLEY_ID or env_kwargs.get("points_to_win") != 1:
        return {}
    return {SCORE_OWN: 0.0, SCORE_OTHER: 0.0}


def observation_history(run: dict) -> int:
    """How many steps of observations and actions a run's policy sees
    (:mod:`drubble_gym.wrappers`; the ``observation_history`` hyperparameter, 0 for none)."""
    return int((run.get("hyperparams") or {}).get("observation_history") or 0)
