"""``ZeroController``: always the zero action (the passive plant)."""

from __future__ import annotations

import numpy as np

from .base import BaseController


class ZeroController(BaseController):
    """Applies no force at all: ``act(obs) = 0``.

    On Drubble-v0 the stool then settles at its static equilibrium, 0.34 m
    below the target, so the return is small (a floor for every benchmark).
    """

    name = "zero"

    def __init__(self, action_dim: int = 4):
        self.action_dim = int(action_dim)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(self.action_dim, dtype=np.float32)
