"""Env ids for training: registering, checking and making them, their episode lengths,
and fixed-seed resets."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

BENCHMARK_SEEDS = 100


def import_envs() -> None:
    """Register the drubble_gym env ids (importing the package does it)."""
    try:
        import drubble_gym  # noqa: F401
    except ImportError:  # pragma: no cover - package always present in the repo
        pass


def episode_length(env: gym.Env) -> int | None:
    """Steps after which an episode of ``env`` is truncated: the drubble envs' own
    (``task.episode_steps``), else the registry's ``TimeLimit``; None when neither."""
    steps = getattr(getattr(env.unwrapped, "task", None), "episode_steps", None)
    if steps is not None:
        limit = env.spec.max_episode_steps if env.spec is not None else None
        return int(min(steps, limit)) if limit else int(steps)
    spec = env.spec
    return int(spec.max_episode_steps) if spec is not None and spec.max_episode_steps else None


def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make`` after registering the drubble ids (picklable for subprocesses)."""
    import_envs()
    return gym.make(env_id, **kwargs)


class FixedSeedsWrapper(gym.Wrapper):
    """Resets cycle through a fixed list of seeds, whatever seed is passed.

    ``restart()`` (reachable from a VecEnv through ``env_method``) rewinds to the
    first seed, so every evaluation sees the same starts in the same order.
    """

    def __init__(self, env, seeds):
        super().__init__(env)
        self.seeds = [int(s) for s in seeds]
        self._i = 0

    def restart(self) -> None:
        self._i = 0

    def reset(self, *, seed=None, options=None):
        s = self.seeds[self._i % len(self.seeds)]
        self._i += 1
        return self.env.reset(seed=s, options=options)
