"""The episode loop of training and evaluation: the benchmark runner's, one per env step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


def run_episode(env: gym.Env, controller, seed: int | None = None, options: dict | None = None,
                render: bool = False, max_steps: int | None = None, where: str = "") -> dict:
    """Run one episode of ``controller`` on ``env``; return a dict of per-step arrays.

    The controller's actions go to the env as they are, clipped only to the
    action space's bounds (``±Q_max`` for a ``physical_actions=True`` env).
    Keys: ``rewards``; ``actions`` as fractions of the action space's bound
    (normalized, for effort figures); ``seat_error`` (when the env reports
    it); ``Q`` (physical forces, when reported); ``terminated``,
    ``truncated``, ``length``, ``return``, ``termination`` (reason or None)
    and ``info`` (the last step's info). It is the benchmark's one episode
    loop (``drubble_gym.benchmark.runner.run_episode``): a controller that
    raises, or returns the wrong shape or NaN, gets an error naming it (and
    ``where``, e.g. the benchmark condition).
    """
    from drubble_gym.benchmark.runner import run_episode as run_checked_episode

    name = getattr(controller, "name", type(controller).__name__)
    return run_checked_episode(env, controller, seed=seed, name=str(name), where=where,
                               options=options, render=render, max_steps=max_steps)


def mean_return(env: gym.Env, controller, seeds) -> tuple[float, float, list[float]]:
    """Mean and standard deviation of the return from ``reset(seed=s)`` for each seed."""
    returns = [run_episode(env, controller, seed=int(s))["return"] for s in seeds]
    return float(np.mean(returns)), float(np.std(returns)), returns
