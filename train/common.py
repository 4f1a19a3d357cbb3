"""Pieces shared by training, evaluation and the benchmark."""

from __future__ import annotations

import difflib
import json
from pathlib import Path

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
    drubble = [k for k in known if "rubble" in k]
    raise SystemExit(
        f"error: unknown env id {env_id!r}.{hint} Registered drubble ids: {drubble or 'none'}"
    )


def make_env(env_id: str, **kwargs):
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


def is_drubble(env_id: str) -> bool:
    return "rubble" in env_id


def read_run(run_dir: Path) -> dict:
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a training run (no {RUN_FILE})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt run file {path}: {exc}") from exc


def write_run(run_dir: Path, info: dict) -> None:
    path = Path(run_dir) / RUN_FILE
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(info, indent=2, sort_keys=True, default=str))
    tmp.replace(path)


def run_episode(env, controller, seed=None, options=None, render: bool = False, max_steps=None):
    """Run one episode of ``controller`` on ``env``; return a dict of per-step arrays.

    Keys: ``rewards``, ``actions`` (normalized, clipped), ``seat_error`` (when the
    env reports it), ``Q`` (physical forces, when reported), ``terminated``,
    ``truncated``, ``length``, ``return``, ``termination`` (reason or None).
    """
    obs, info = env.reset(seed=seed, options=options)
    controller.reset()
    rewards, actions, errors, forces = [], [], [], []
    terminated = truncated = False
    reason = None
    steps = 0
    while True:
        a = np.asarray(controller.act(obs), dtype=np.float32)
        if isinstance(env.action_space, gym.spaces.Box):
            a = np.clip(a, env.action_space.low, env.action_space.high)
        obs, r, terminated, truncated, info = env.step(a)
        rewards.append(float(r))
        actions.append(a)
        if "seat_error" in info:
            errors.append(float(info["seat_error"]))
        if "Q" in info:
            forces.append(np.asarray(info["Q"], dtype=np.float64))
        steps += 1
        if render and env.render_mode != "human":  # human mode draws in step()
            env.render()
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            reason = info.get("termination")
            break
    return {
        "rewards": np.asarray(rewards),
        "actions": np.asarray(actions),
        "seat_error": np.asarray(errors),
        "Q": np.asarray(forces) if forces else np.zeros((0, 0)),
        "terminated": bool(terminated),
        "truncated": bool(truncated),
        "length": steps,
        "return": float(np.sum(rewards)),
        "termination": reason,
    }


def mean_return(env, controller, seeds) -> tuple[float, float, list[float]]:
    returns = [run_episode(env, controller, seed=int(s))["return"] for s in seeds]
    return float(np.mean(returns)), float(np.std(returns)), returns


def lqr_for_env(env):
    """An ``LQRController`` for a Drubble env's nominal plant and target."""
    from drubble_gym.controllers import LQRController

    u = env.unwrapped
    return LQRController(
        params=u.params, target_x=u.target_x, target_y=u.target_y, dt=u.dt
    )
