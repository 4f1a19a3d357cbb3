"""Pieces shared by training, evaluation and the benchmark."""

from __future__ import annotations

import difflib
import json
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

RUN_FILE = "run.json"
BENCHMARK_SEEDS = 100


def import_envs() -> None:
    """Register the drubble_gym env ids (importing the package does it)."""
    try:
        import drubble_gym  # noqa: F401
    except ImportError:  # pragma: no cover - package always present in the repo
        pass


def check_env_id(env_id: str) -> str:
    """Raise ``SystemExit`` with a helpful message when ``env_id`` is not registered."""
    import_envs()
    if env_id in gym.registry:
        return env_id
    known = sorted(gym.registry.keys())
    close = difflib.get_close_matches(env_id, known, n=3)
    hint = f" Did you mean: {', '.join(close)}?" if close else ""
    from .tasks import PROFILES

    raise SystemExit(
        f"error: unknown env id {env_id!r}.{hint} Drubble ids: {', '.join(PROFILES)}"
    )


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


def read_run(run_dir: Path) -> dict:
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a training run (no {RUN_FILE})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt run file {path}: {exc}") from exc


def write_run(run_dir: Path, info: dict) -> None:
    """Write ``run.json`` atomically (a reader sees the old file or the new one)."""
    text = json.dumps(info, indent=2, sort_keys=True, default=str)
    atomic_write(Path(run_dir) / RUN_FILE, lambda tmp: tmp.write_text(text))


def atomic_write(path: Path, write) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, flush it to disk,
    then rename it onto ``path``: ``path`` is either complete or untouched."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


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
