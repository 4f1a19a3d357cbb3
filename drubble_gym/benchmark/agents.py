"""The shipped agents' check (:mod:`drubble_gym.controllers.pretrained`): episode returns
through the benchmark's episode loop."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gymnasium as gym

from ..controllers.pretrained import agent_record, pretrained
from .runner import run_episode

__all__ = ["check_returns", "episode_returns"]


def episode_returns(env_id: str, controller: Any, env_kwargs: dict,
                    seeds: Iterable[int]) -> list[float]:
    """``controller``'s episode return from ``reset(seed=s)`` of ``gymnasium.make(env_id,
    **env_kwargs)`` for each seed, through :func:`~drubble_gym.benchmark.runner.run_episode`."""
    import drubble_gym  # noqa: F401  (registers the envs)

    env = gym.make(env_id, **env_kwargs)
    try:
        return [float(run_episode(env, controller, seed=int(s), name="agent")["return"])
                for s in seeds]
    finally:
        env.close()


def check_returns(env_id: str) -> list[float]:
    """The shipped agent's returns on its record's check seeds, played again."""
    check = agent_record(env_id)["check"]
    return episode_returns(env_id, pretrained(env_id), check.get("env_kwargs", {}),
                           check["seeds"])
