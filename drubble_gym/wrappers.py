"""Observation history: the last ``k`` observations and actions as the observation.

A delay of ``d`` steps or an actuator lag hides part of the plant's state from the
current observation: the actions still in flight, the actuator's output. The field's
answer without a recurrent policy is a history of the last observations and of the
actions sent. :class:`ObservationHistory` wraps a single env and
:class:`VectorObservationHistory` a vector env with next-step autoreset (the drubble
envs' native vector envs, ``gymnasium.make_vec(..., vectorization_mode="sync")``); the
two give the same observations for the same actions and seeds.

The observation at step ``t`` is, flat and float32,

    ``[o_t, o_{t-1}, ..., o_{t-k+1}, a_{t-1}, a_{t-2}, ..., a_{t-k}]``

where ``o`` is the wrapped env's observation and ``a`` the action given to ``step``
clipped to the action space. At reset the earlier observations are the first one
and the earlier actions zero. ``k = 1`` adds the last action only.

A policy trained on the stacked observation acts on the env's own observations
through :class:`ControllerHistory`, which keeps the same history from what the
controller sees and sends (the run's policies do, with ``observation_history`` in
their run's hyperparameters).

Tasks with a mirror symmetry (``env.unwrapped.task.mirror_symmetry()``) keep it:
:meth:`ObservationHistory.mirror_symmetry` gives the mirror of the stacked
observation (each stacked observation and action mirrored as the task mirrors them).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

__all__ = ["ControllerHistory", "HistoryStack", "ObservationHistory", "VectorObservationHistory",
           "history_space"]


def _check_length(length: Any) -> int:
    if isinstance(length, bool) or not isinstance(length, (int, np.integer)) or length < 1:
        raise ValueError(f"the history length must be an integer >= 1, got {length!r}")
    return int(length)


def _check_boxes(observation_space: gym.Space, action_space: gym.Space) -> None:
    for what, space in (("observation", observation_space), ("action", action_space)):
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"an observation history needs flat Box {what} spaces, got {space}")


def history_space(observation_space: gym.spaces.Box, action_space: gym.spaces.Box,
                  length: int) -> gym.spaces.Box:
    """The stacked observation's space (module docstring) for ``length`` steps."""
    _check_boxes(observation_space, action_space)
    length = _check_length(length)
    low = np.concatenate([np.tile(observation_space.low, length),
                          np.tile(action_space.low, length)])
    high = np.concatenate([np.tile(observation_space.high, length),
                           np.tile(action_space.high, length)])
    return gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def _mirror(env: Any, length: int) -> Any:
    """The task's mirror of the stacked observation, or None without one."""
    task = getattr(env.unwrapped, "task", None)
    mirror = getattr(task, "mirror_symmetry", None)
    symmetry = mirror() if mirror is not None else None
    if symmetry is None:
        return None
    act_dim = len(symmetry.action_signs)
    return type(symmetry)(
        observation_signs=np.concatenate([np.tile(symmetry.observation_signs, length),
                                          np.tile(symmetry.action_signs, length)]),
        observation_centre=np.concatenate([np.tile(symmetry.observation_centre, length),
                                           np.zeros(act_dim * length)]),
        action_signs=np.asarray(symmetry.action_signs))


class HistoryStack:
    """The histories of ``n`` envs: ``obs`` ``(n, k, obs_dim)``, newest first, and
    ``actions`` ``(n, k, act_dim)``."""

    def __init__(self, n: int, length: int, obs_dim: int, act_space: gym.spaces.Box) -> None:
        self.obs = np.zeros((n, length, obs_dim), dtype=np.float32)
        self.actions = np.zeros((n, length, act_space.shape[0]), dtype=np.float32)
        self.low, self.high = act_space.low, act_space.high

    def start(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """The envs ``rows`` begin an episode at ``obs`` (one row per env in ``rows``)."""
        self.obs[rows] = obs[:, None, :]
        self.actions[rows] = 0.0

    def push(self, rows: np.ndarray, obs: np.ndarray, actions: np.ndarray) -> None:
        """The envs ``rows`` stepped with ``actions`` and now observe ``obs``."""
        self.obs[rows, 1:] = self.obs[rows, :-1]
        self.obs[rows, 0] = obs
        self.actions[rows, 1:] = self.actions[rows, :-1]
        self.actions[rows, 0] = np.clip(actions, self.low, self.high)

    def stacked(self) -> np.ndarray:
        n = self.obs.shape[0]
        return np.concatenate([self.obs.reshape(n, -1), self.actions.reshape(n, -1)], axis=1)


class ControllerHistory:
    """The history a controller keeps for itself: :meth:`stacked` turns the env's
    observation into the stacked one :class:`ObservationHistory` would give, from the
    observations it was shown and the actions :meth:`record`-ed since :meth:`restart`
    (the first observation after a restart begins the history, as a reset does)."""

    def __init__(self, length: int, obs_dim: int, action_space: gym.spaces.Box) -> None:
        self.length = _check_length(length)
        self.obs_dim = int(obs_dim)
        self._stack = HistoryStack(1, self.length, self.obs_dim, action_space)
        self._all = np.ones(1, dtype=bool)
        self._last = np.zeros((1, action_space.shape[0]), dtype=np.float32)
        self._fresh = True

    def restart(self) -> None:
        """The next observation begins a new episode's history."""
        self._fresh = True

    def stacked(self, obs: np.ndarray) -> np.ndarray:
        """The stacked observation for the env's observation ``obs`` ``(obs_dim,)``."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"a policy with an observation history acts on one observation "
                             f"of shape ({self.obs_dim},) at a time, got {obs.shape}")
        if self._fresh:
            self._stack.start(self._all, obs[None])
            self._fresh = False
        else:
            self._stack.push(self._all, obs[None], self._last)
        return self._stack.stacked()[0]

    def record(self, action: np.ndarray) -> None:
        """The action sent for the last observation (clipped as the wrapper clips it)."""
        self._last[0] = np.asarray(action, dtype=np.float32).reshape(-1)

    def current(self) -> np.ndarray:
        """The stacked observation :meth:`stacked` returned last."""
        return self._stack.stacked()[0]


class ObservationHistory(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A single env whose observation is its last ``length`` observations and actions
    (module docstring). Rewards, terminations and ``info`` are the wrapped env's."""

    def __init__(self, env: gym.Env, length: int) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, length=length)
        gym.Wrapper.__init__(self, env)
        self.length = _check_length(length)
        self.observation_space = history_space(env.observation_space, env.action_space,
                                               self.length)
        self._stack = HistoryStack(1, self.length, env.observation_space.shape[0], env.action_space)
        self._all = np.zeros(1, dtype=bool)
        self._all[0] = True

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._stack.start(self._all, np.asarray(obs, dtype=np.float32)[None])
        return self._stack.stacked()[0], info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._stack.push(self._all, np.asarray(obs, dtype=np.float32)[None],
                         np.asarray(action, dtype=np.float32)[None])
        return self._stack.stacked()[0], reward, terminated, truncated, info

    def mirror_symmetry(self) -> Any:
        """The task's mirror of the stacked observation (None without one)."""
        return _mirror(self.env, self.length)


class VectorObservationHistory(gym.vector.VectorWrapper):
    """A vector env with next-step autoreset whose observations are each env's last
    ``length`` observations and actions, as :class:`ObservationHistory` gives them: an
    env that ended its episode at the last step starts its history again at this
    step's observation (the first of its next episode; its action was not applied)."""

    def __init__(self, env: gym.vector.VectorEnv, length: int) -> None:
        super().__init__(env)
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode != AutoresetMode.NEXT_STEP:
            raise ValueError(f"VectorObservationHistory needs next-step autoreset, the env "
                             f"has {mode}")
        self.length = _check_length(length)
        self.single_observation_space = history_space(
            env.single_observation_space, env.single_action_space, self.length)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              env.num_envs)
        self._stack = HistoryStack(env.num_envs, self.length, env.single_observation_space.shape[0],
                             env.single_action_space)
        self._restarting = np.zeros(env.num_envs, dtype=bool)

    def reset(self, *, seed: Any = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        self._stack.start(mask, np.asarray(obs, dtype=np.float32)[mask])
        self._restarting[mask] = False
        return self._stack.stacked(), info

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict]:
        obs, rewards, terminated, truncated, info = self.env.step(actions)
        obs = np.asarray(obs, dtype=np.float32)
        restarting = self._restarting
        stepped = ~restarting
        self._stack.push(stepped, obs[stepped],
                         np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)[stepped])
        self._stack.start(restarting, obs[restarting])
        self._restarting = np.logical_or(terminated, truncated)
        return self._stack.stacked(), rewards, terminated, truncated, info

    def mirror_symmetry(self) -> Any:
        """The task's mirror of the stacked observation (None without one)."""
        return _mirror(self.env, self.length)
