"""The single-env shell: one Gymnasium ``Env`` for every task.

A task's env class is this shell with the task's config class and its manual
(the docstring ``help(env.unwrapped)`` shows)::

    class DrubbleEnv(TaskEnv):
        \"\"\"## Description ...\"\"\"
        task_class = DrubbleTask
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from ..params import Params
from .batch import EnvBatch, parse_reset_options
from .kernels import REFUSED
from .task import HudValues, Task

__all__ = ["TaskEnv", "check_render_mode"]

_KERNEL_ACTION_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def check_render_mode(render_mode: str | None, modes: list[str]) -> None:
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")


def warn_no_render_mode(env_id: str) -> None:
    gym.logger.warn(
        "You are calling render method without specifying any render mode. "
        "You can specify the render_mode at initialization, "
        f'e.g. gym.make("{env_id}", render_mode="rgb_array")'
    )


class TaskEnv(gym.Env[np.ndarray, np.ndarray]):
    """One env of a task (see the task env's own docstring for its manual)."""

    task_class: ClassVar[type[Task]]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"],
                                          "render_fps": 50}

    def __init__(self, render_mode: str | None = None, params: Params | None = None,
                 **kwargs: Any) -> None:
        self._renderer = None
        self.task = self.task_class.from_kwargs(params=params, **kwargs)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self.observation_space = self.task.observation_space()
        self.action_space = self.task.action_space()
        self._batch = EnvBatch(self.task, 1)
        #: Whether every info reports the episode's disturbance levels (some keyword is a range).
        self._randomized = self.task.randomized
        self._episode_steps = self.task.episode_steps
        self._started = False
        self._steps = 0
        self._return = 0.0
        self._last_reward = 0.0

    # Read-only views of the configuration and the episode, for controllers and scripts.
    @property
    def params(self) -> Params:
        """The nominal plant (``task.params``)."""
        return self.task.params

    @property
    def plant(self) -> Params:
        """This episode's plant (differs from ``params`` with ``param_spread``)."""
        return self._batch.plants[0]

    @property
    def dt(self) -> float:
        return self.task.dt

    @property
    def state(self) -> np.ndarray | None:
        """A copy of the player's full-precision state (float64), or None before reset."""
        return self._batch.records["player"][0].copy() if self._started else None

    @property
    def elapsed_steps(self) -> int:
        return self._steps

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        rows, _ = parse_reset_options(self.task, options, 1)
        # Everything is checked before anything changes: a refused reset leaves
        # the env, its episode and its random stream as they were.
        saved_rng = self._np_random, self._np_random_seed
        saved_state = None if self._np_random is None else self._np_random.bit_generator.state
        super().reset(seed=seed)
        try:
            self._batch.start([0], [self.np_random], rows)
        except ValueError:
            self._np_random, self._np_random_seed = saved_rng
            if saved_state is not None:
                self._np_random.bit_generator.state = saved_state
            raise
        self._started = True
        self._steps = 0
        self._return = 0.0
        self._last_reward = 0.0
        if self.render_mode == "human":
            self.render()
        info = {"disturbance": self._batch.report(0)} if self._randomized else {}
        return self._batch.obs[0].copy(), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise ResetNeeded("call reset() before step()")
        # A float array goes to the kernel as it is (it only reads it); anything else is
        # converted first.
        a = action if type(action) is np.ndarray and action.dtype in _KERNEL_ACTION_DTYPES \
            else np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,), got shape {a.shape}: {action!r}")
        batch = self._batch
        code = self.task.kernels.step_one(batch.records, a, batch.p, batch.cfg, batch.obs,
                                          batch.out)
        if code == REFUSED:
            raise ValueError(f"action must be finite, got {action!r}")
        reward, info = batch.step_result(0)
        if self._randomized:
            info["disturbance"] = batch.report(0)
        terminated = code > 0
        if terminated:
            info["termination"] = self.task.termination_reasons[code]
        self._steps += 1
        truncated = self._steps >= self._episode_steps
        self._return += reward
        self._last_reward = reward
        if self.render_mode == "human":
            self.render()
        return batch.first_obs.copy(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            warn_no_render_mode(self.spec.id if self.spec is not None else self.task.env_id)
            return None
        if not self._started:
            raise ResetNeeded("call reset() before render()")
        if self._renderer is None:
            from ..rendering import DrubbleRenderer

            self._renderer = DrubbleRenderer(self.render_mode, fps=self.metadata["render_fps"],
                                             **self.task.renderer_options())
        last_output = self._batch.out[0] if self._steps else None
        hud = HudValues(self._steps, self._last_reward, self._return, last_output)
        return self._renderer.draw(**self.task.scene(self._batch.records[0], self.plant, hud))

    def get_keys_to_action(self) -> dict[tuple[int, ...], np.ndarray]:
        """The human controls for ``gymnasium.utils.play.play`` (``drubble_gym.play.keyboard``)."""
        from ..play.keyboard import keys_to_action

        return keys_to_action()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # a pygame window does not pickle
        return state
