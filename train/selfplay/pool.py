"""The pool of a self-play run: its frozen opponents (or partners), drawn per episode."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from drubble_gym.controllers.policy import PolicyController
from train.policies.load import load_snapshot


def check_share(computer_share: float, computer: Any) -> None:
    if not 0.0 <= computer_share <= 1.0:
        raise ValueError(f"computer_share must be in [0, 1], got {computer_share}")
    if computer_share > 0.0 and computer is None:
        raise ValueError("computer_share > 0 needs a computer controller")


class BatchPoolOpponents:
    """The opponents of ``n_envs`` envs of one native vector env, asked for all their
    actions at once (``acts_on_batches``).

    ``refresh()`` picks at most ``slots`` policies of the pool (the newest always among
    them, the others drawn uniformly); ``redraw(envs)`` gives each of those envs, for its
    next episode, the ``computer`` with probability ``computer_share``, else one of the
    picked policies. ``act`` evaluates each policy once on the observations of the envs
    it plays (each with its own normalization statistics) and the computer env by env.
    ``reset()`` (which the vector env calls on every reset, full or partial) only makes
    the first draw: the trainer redraws the envs whose episode ended."""

    acts_on_batches = True

    def __init__(self, n_envs: int, pool: list[Path], seed: int = 0, computer: Any = None,
                 computer_share: float = 0.0, slots: int = 4) -> None:
        check_share(computer_share, computer)
        if not (isinstance(slots, int) and slots >= 1):
            raise ValueError(f"slots must be a whole number >= 1, got {slots!r}")
        self.n_envs = int(n_envs)
        self.pool = pool
        self.rng = np.random.default_rng(seed)
        self.computer = computer
        self.computer_share = float(computer_share)
        self.slots = slots
        self._loaded: dict[Path, PolicyController] = {}
        self.picked: list[PolicyController] = []
        self.assignment = np.full(self.n_envs, -2, dtype=np.int64)  # -1: computer, -2: none

    def refresh(self) -> None:
        newest = self.pool[-1]
        others = self.pool[:-1]
        k = min(self.slots - 1, len(others))
        chosen = [newest] + [others[i] for i in self.rng.choice(len(others), k, replace=False)]
        for path in chosen:
            if path not in self._loaded:
                self._loaded[path] = load_snapshot(path)
        self.picked = [self._loaded[p] for p in chosen]
        # envs keep their slot index; an index past the new list is redrawn
        stale = np.flatnonzero(self.assignment >= len(self.picked))
        if stale.size:
            self.redraw(stale)

    def redraw(self, envs: Any) -> None:
        if not self.picked:
            self.refresh()
        envs = np.asarray(envs, dtype=np.int64)
        computer = self.rng.random(envs.size) < self.computer_share
        slot = self.rng.integers(0, len(self.picked), envs.size)
        self.assignment[envs] = np.where(computer, -1, slot)

    def is_computer(self) -> np.ndarray:
        """Which envs play the computer this episode (bool per env)."""
        return self.assignment == -1

    def reset(self) -> None:
        if (self.assignment == -2).any():
            self.redraw(np.flatnonzero(self.assignment == -2))

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        actions = np.zeros((obs.shape[0], 4), dtype=np.float64)
        self.reset()  # draws for any env not drawn yet
        for k in np.unique(self.assignment):
            envs = np.flatnonzero(self.assignment == k)
            if k == -1:
                for i in envs:
                    actions[i] = self.computer.act(obs[i])
            else:
                actions[envs] = self.picked[k].act(obs[envs])
        return actions
