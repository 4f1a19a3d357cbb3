"""``RandomController``: uniform random actions from a seeded generator."""

from __future__ import annotations

import numpy as np

from .base import BaseController


class RandomController(BaseController):
    """Uniform random normalized actions in ``[-1, 1]^action_dim``.

    The generator is seeded once at construction (``seed``) so that a
    benchmark is reproducible; ``reset(seed=...)`` re-seeds it when given a
    seed and otherwise keeps drawing from the same stream.
    """

    name = "random"

    def __init__(self, seed: int | None = 0, action_dim: int = 4):
        self.seed = seed
        self.action_dim = int(action_dim)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=self.action_dim).astype(np.float32)

    def __repr__(self) -> str:
        return f"RandomController(seed={self.seed})"
