"""A Gymnasium ``VectorEnv`` presented to Stable-Baselines3 as a ``VecEnv``.

``gym.make_vec("Drubble-v0", num_envs=N)`` steps all N envs in one compiled
kernel, while ``DummyVecEnv`` steps N Python env objects one after the other.
:class:`GymVectorVecEnv` lets SB3 (any algorithm, ``VecNormalize`` on top) use
the first in place of the second, with the same results for the same seeds::

    from train.sb3.vec_env import make_native_vec_env
    venv = make_native_vec_env("Drubble-v0", n_envs=64, seed=0, monitor_dir="runs/x/monitor")

What the adapter translates:

* **Autoreset.** SB3 expects same-step autoreset: the step in which an env
  finishes returns its reset observation, the last observation of the episode
  goes into ``infos[i]["terminal_observation"]``. Gymnasium's native vector
  envs (``metadata["autoreset_mode"]``) use next-step autoreset: the *next*
  step resets the env and ignores its action. For next-step and disabled
  autoreset the adapter resets the finished envs at once with
  ``reset(options={"reset_mask": done})``, which resets only those envs (from
  their own random generators, as a single env's ``reset()`` does) and clears
  their pending autoreset; the envs that did not finish are not touched. For
  same-step autoreset it reads ``info["final_obs"]``.
* **Flags.** ``done = terminated | truncated`` and
  ``infos[i]["TimeLimit.truncated"] = truncated and not terminated``, as
  ``DummyVecEnv`` sets them.
* **Episode statistics**, as ``Monitor`` records them: at the end of an
  episode ``infos[i]["episode"] = {"r": return, "l": length, "t": seconds
  since the adapter was created}`` (``r`` and ``t`` rounded to 6 decimals), and,
  with ``monitor_dir``, one ``vector.monitor.csv`` in Monitor's format for all
  envs (``stable_baselines3.common.monitor.load_results`` reads it).
* **Infos.** The vector env's info dict of arrays (with ``_key`` masks) is
  split into one dict per env. ``info_keys`` limits which keys are copied
  (``()`` keeps only the keys SB3 itself sets, the fastest choice for training).
* **Seeding.** ``seed(s)`` then ``reset()`` seeds env ``i`` with ``s + i``, as
  ``DummyVecEnv`` over ``make_vec_env(..., seed=s)`` does; the reset after that
  does not reseed.
* ``get_attr``/``set_attr``/``env_method`` reach the vector env itself (one
  object for all sub-envs): a value read is repeated for every requested
  index; ``set_attr`` and ``env_method`` act on all envs at once and refuse a
  subset of them. ``render()`` tiles the sub-envs' ``rgb_array`` frames.

The Drubble vector envs step in a parallel numba kernel. When other processes
keep the cores busy, that kernel waits for its threads at every step and the
adapter falls behind ``DummyVecEnv``; ``numba.set_num_threads(1)`` before
training avoids it (``python benchmarks/bench_sb3.py`` against
``--numba-threads 0`` shows the difference on the machine at hand).

Rewards are returned as ``float32`` and observations as the observation
space's dtype, as ``DummyVecEnv`` returns them.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.monitor import Monitor, ResultsWriter
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

#: the file name (without ".monitor.csv") of the adapter's monitor CSV
MONITOR_NAME = "vector"


def split_info(info: dict[str, Any], n: int, keys: Iterable[str] | None = None
               ) -> list[dict[str, Any]]:
    """One dict per env from a Gymnasium vector ``info`` (arrays masked by ``_key``).

    ``keys`` limits the copied keys (None: all of them). Nested dicts (such as
    ``final_info``) are split the same way.
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    names = [k for k in info if not k.startswith("_")] if keys is None else list(keys)
    for key in names:
        if key not in info:
            continue
        value = info[key]
        mask = info.get("_" + key)
        rows = range(n) if mask is None else np.flatnonzero(mask)
        if isinstance(value, dict):
            nested = split_info(value, n)
            for i in rows:
                out[i][key] = nested[i]
        else:
            for i in rows:
                out[i][key] = value[i]
    return out


class GymVectorVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a Gymnasium ``VectorEnv`` (see the module docstring).

    :param venv: the vector env (``gym.make_vec(...)``); its autoreset mode is
        read from ``venv.metadata["autoreset_mode"]`` (next-step when absent).
    :param monitor_dir: folder for ``vector.monitor.csv`` (None: no file).
    :param info_keys: vector-info keys copied into the per-env infos (None: all).
    :param env_id: written into the monitor CSV's header.
    """

    def __init__(self, venv: VectorEnv, monitor_dir: str | os.PathLike | None = None,
                 info_keys: Sequence[str] | None = None, env_id: str | None = None) -> None:
        if not isinstance(venv, VectorEnv):
            raise TypeError(f"venv must be a gymnasium.vector.VectorEnv, got {type(venv).__name__}")
        mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if isinstance(mode, str):
            mode = AutoresetMode(mode)
        if not isinstance(mode, AutoresetMode):
            raise ValueError(f"unknown autoreset_mode {mode!r} in the vector env's metadata")
        self.venv = venv
        self.autoreset_mode = mode
        self.info_keys = None if info_keys is None else tuple(info_keys)
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.metadata = {**venv.metadata, **self.metadata}
        n = self.num_envs
        self._actions: np.ndarray | None = None
        self._episode_returns = np.zeros(n, dtype=np.float64)
        self._episode_lengths = np.zeros(n, dtype=np.int64)
        self._t_start = time.time()
        self._writer: ResultsWriter | None = None
        if monitor_dir is not None:
            os.makedirs(monitor_dir, exist_ok=True)
            spec = getattr(venv, "spec", None)
            name = env_id or (spec.id if spec is not None else None)
            self._writer = ResultsWriter(os.path.join(os.fspath(monitor_dir), MONITOR_NAME),
                                         header={"t_start": self._t_start, "env_id": str(name)})

    # ------------------------------------------------------------------ stepping

    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options
        kwargs: dict[str, Any] = {}
        if any(options):
            if any(o != options[0] for o in options):
                raise ValueError("a vector env takes one options dict for all envs; "
                                 "set_options() was given different options per env")
            kwargs["options"] = dict(options[0])
        obs, info = self.venv.reset(seed=seeds, **kwargs)
        self.reset_infos = split_info(info, self.num_envs, self.info_keys)
        self._reset_seeds()
        self._reset_options()
        self._episode_returns[:] = 0.0
        self._episode_lengths[:] = 0
        return self._as_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        self._episode_returns += rewards
        self._episode_lengths += 1
        infos = split_info(info, self.num_envs, self.info_keys)
        for i, flag in enumerate((truncated & ~terminated).tolist()):
            infos[i]["TimeLimit.truncated"] = flag
        if dones.any():
            obs = self._finish_episodes(obs, info, dones, infos)
        return self._as_obs(obs), np.asarray(rewards, dtype=np.float32), dones, infos

    def _finish_episodes(self, obs: np.ndarray, info: dict[str, Any], dones: np.ndarray,
                         infos: list[dict[str, Any]]) -> np.ndarray:
        """Terminal observations and episode records; returns the reset observations."""
        done_idx = np.flatnonzero(dones)
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            final = info["final_obs"]
            terminal = {i: final[i] for i in done_idx}
            reset_obs, reset_info = obs, {}
        else:
            terminal = {i: obs[i].copy() for i in done_idx}
            reset_obs, reset_info = self.venv.reset(options={"reset_mask": dones.copy()})
            reset_obs = np.where(dones.reshape((-1,) + (1,) * (obs.ndim - 1)), reset_obs, obs)
        now = round(time.time() - self._t_start, 6)
        split_reset = split_info(reset_info, self.num_envs, self.info_keys)
        for i in done_idx:
            episode = {"r": round(float(self._episode_returns[i]), 6),
                       "l": int(self._episode_lengths[i]), "t": now}
            infos[i]["terminal_observation"] = terminal[i]
            infos[i]["episode"] = episode
            self.reset_infos[i] = split_reset[i]
            if self._writer is not None:
                self._writer.write_row(episode)
        self._episode_returns[done_idx] = 0.0
        self._episode_lengths[done_idx] = 0
        return reset_obs

    def _as_obs(self, obs: Any) -> VecEnvObs:
        if isinstance(obs, np.ndarray) and self.observation_space.dtype is not None:
            return np.asarray(obs, dtype=self.observation_space.dtype)
        return obs

    # ------------------------------------------------------------------ the rest of VecEnv

    def close(self) -> None:
        self.venv.close()
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        frames = self.venv.render()
        return [None] * self.num_envs if frames is None else list(frames)

    def _target(self, name: str) -> Any:
        """The object holding attribute ``name``: the vector env or what it wraps."""
        for obj in (self.venv, getattr(self.venv, "unwrapped", self.venv)):
            if hasattr(obj, name):
                return obj
        raise AttributeError(f"the vector env has no attribute {name!r}")

    def _all_indices(self, indices: VecEnvIndices, what: str) -> list[int]:
        idx = list(self._get_indices(indices))
        if sorted(idx) != list(range(self.num_envs)):
            raise ValueError(f"{what} acts on the vector env as a whole; it cannot target "
                             f"envs {idx} of {self.num_envs} alone")
        return idx

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self._target(attr_name), attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._all_indices(indices, "set_attr")
        try:
            target = self._target(attr_name)
        except AttributeError:
            target = self.venv
        setattr(target, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        idx = self._all_indices(indices, "env_method")
        method = getattr(self._target(method_name), method_name)
        if not callable(method):
            raise TypeError(f"the vector env's {method_name!r} is not a method "
                            "(read it with get_attr)")
        result = method(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """True for ``Monitor`` (the adapter records episodes as it does), else False."""
        wrapped = issubclass(wrapper_class, Monitor)
        return [wrapped for _ in self._get_indices(indices)]


def make_native_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None,
                        env_kwargs: dict[str, Any] | None = None,
                        monitor_dir: str | os.PathLike | None = None,
                        info_keys: Sequence[str] | None = (), history: int = 0,
                        **make_vec_kwargs: Any) -> GymVectorVecEnv:
    """``gym.make_vec(env_id, num_envs=n_envs, ...)`` as an SB3 ``VecEnv``.

    The counterpart of ``make_vec_env(env_id, n_envs, seed, monitor_dir=...)``:
    with ``seed`` the first ``reset()`` seeds env ``i`` with ``seed + i``.
    ``info_keys`` defaults to ``()`` (only SB3's own keys; pass None for all).
    ``history`` > 0 puts :class:`~drubble_gym.wrappers.VectorObservationHistory` of that
    many steps on the vector env.
    """
    import drubble_gym  # noqa: F401  (registers the drubble env ids)

    if not isinstance(n_envs, (int, np.integer)) or isinstance(n_envs, bool) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive int, got {n_envs!r}")
    if seed is not None and (not isinstance(seed, (int, np.integer)) or isinstance(seed, bool)):
        raise TypeError(f"seed must be an int or None, got {seed!r}")
    venv = gym.make_vec(env_id, num_envs=int(n_envs), **dict(env_kwargs or {}), **make_vec_kwargs)
    if history:
        from drubble_gym.wrappers import VectorObservationHistory

        venv = VectorObservationHistory(venv, history)
    adapter = GymVectorVecEnv(venv, monitor_dir=monitor_dir, info_keys=info_keys, env_id=env_id)
    if seed is not None:
        adapter.seed(int(seed))
    return adapter
