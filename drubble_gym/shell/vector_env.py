"""The native vector shell: ``num_envs`` envs of one task in one compiled kernel.

Semantics are those of ``gymnasium.vector.SyncVectorEnv`` over the task's
single env, with next-step autoreset (``metadata["autoreset_mode"]``): the step
after an env terminates or truncates resets it and returns its first
observation with reward 0 and both flags False. Each sub-env has its own
generator, seeded ``seed + i`` as ``SyncVectorEnv`` seeds its envs, so with the
same seeds and actions the two give the same observations, rewards, flags and
infos.

When some disturbance keyword is a range, every reset and step info holds
``info["disturbance"]``, each env's current episode's levels as
``SyncVectorEnv`` nests the single envs' ``info["disturbance"]`` dicts: one
array over the envs per keyword given as a range, each with its ``_key`` mask,
and the mask ``info["_disturbance"]`` (a step reports every env, the envs it
resets their new episodes'; a reset the envs it resets).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from ..params import Params
from .batch import EnvBatch, parse_reset_options
from .env import check_render_mode, warn_no_render_mode
from .task import HudValues, Task

__all__ = ["TaskVectorEnv", "checked_actions", "reset_mask", "vector_seeds"]


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def vector_seeds(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Per-env seeds as ``SyncVectorEnv`` derives them: ``seed + i`` from an int."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed must be an int, None or a list of {n} seeds, got {len(seeds)}")
    return seeds


def reset_mask(mask: Any, n: int, reset_called: bool) -> np.ndarray:
    """The envs a vector reset applies to (all of them without a mask)."""
    if mask is None:
        return np.ones(n, dtype=bool)
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,) \
            or not mask.any():
        raise ValueError(f'options["reset_mask"] must be a bool array of shape ({n},) '
                         f"with at least one True, got {mask!r}")
    if not reset_called and not mask.all():
        raise ResetNeeded("the first reset must reset every env")
    return mask


#: Action arrays the kernels take as they are (they only read them; float32 to float64
#: is exact, so both give the same steps).
_KERNEL_ACTION_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


@njit(cache=True)
def _all_finite(a):
    for value in a.flat:
        if not math.isfinite(value):
            return False
    return True


def checked_actions(actions: Any, n: int) -> np.ndarray:
    """A batch of actions as a float ``(n, 4)`` array, all finite, or a ValueError.

    A float32 or float64 numpy array is returned as it is (the kernels only read it);
    anything else is converted to float64.
    """
    if type(actions) is np.ndarray and actions.dtype in _KERNEL_ACTION_DTYPES:
        a = actions
    else:
        a = np.asarray(actions, dtype=np.float64)
    if a.shape != (n, 4):
        raise ValueError(f"actions must have shape ({n}, 4), got {a.shape}")
    if not _all_finite(a):
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1)).tolist()
        raise ValueError(f"actions must be finite; envs {bad} got NaN or infinity")
    return a


class TaskVectorEnv(VectorEnv):
    """``num_envs`` envs of a task stepped together (see the module docstring).

    ``max_episode_steps`` (optional) truncates episodes earlier than the
    task's ``time_limit``, as ``gymnasium.make(..., max_episode_steps=k)``'s
    ``TimeLimit`` does for the single env.
    """

    task_class: ClassVar[type[Task]]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50,
                                          "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None,
                 render_mode: str | None = None, params: Params | None = None,
                 **kwargs: Any) -> None:
        self._renderers: list | None = None  # first, so that close() works on a refused build
        self.num_envs = _check_positive_int("num_envs", num_envs)
        self.task = self.task_class.from_kwargs(params=params, **kwargs)
        self.max_episode_steps = self.task.episode_steps
        if max_episode_steps is not None:
            self.max_episode_steps = min(self.max_episode_steps, _check_positive_int(
                "max_episode_steps", max_episode_steps))
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.dt}
        self.single_observation_space = self.task.observation_space()
        self.single_action_space = self.task.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._batch = EnvBatch(self.task, self.num_envs)
        self._randomized = self.task.randomized
        #: Each info key and the key of its mask.
        self._info_keys = [(name, f"_{name}") for name in self._batch.info_names]
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._reset_called = False

    @property
    def params(self) -> Params:
        return self.task.params

    @property
    def plants(self) -> list[Params]:
        """Each env's plant this episode."""
        return list(self._batch.plants)

    @property
    def states(self) -> np.ndarray:
        """A copy of the players' full-precision states (N, 8)."""
        return self._batch.records["player"].copy()

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        seeds = vector_seeds(seed, n)
        rows, extras = parse_reset_options(self.task, options, n, extra=("reset_mask",))
        mask = reset_mask(extras.get("reset_mask"), n, self._reset_called)
        indices = np.flatnonzero(mask).tolist()
        # Checked and built aside first: a refused reset leaves every env and generator as it was.
        saved = {i: (self._rngs[i], None if self._rngs[i] is None
                     else self._rngs[i].bit_generator.state) for i in indices}
        rngs = [seeding.np_random(seeds[i])[0] if seeds[i] is not None else self._rng(i)
                for i in indices]
        try:
            self._batch.start(indices, rngs, [rows[i] for i in indices])
        except ValueError:
            for i, (rng, state) in saved.items():
                self._rngs[i] = rng
                if rng is not None:
                    rng.bit_generator.state = state
            raise
        for i, rng in zip(indices, rngs):
            self._rngs[i] = rng
        self._prev_done[mask] = False
        self._reset_called = True
        info: dict[str, Any] = {}
        if self._randomized:
            info["disturbance"] = self._batch.vector_report(mask)
            info["_disturbance"] = mask.copy()
        return self._batch.obs.copy(), info

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._reset_called:
            raise ResetNeeded("call reset() before step()")
        a = checked_actions(actions, self.num_envs)
        batch = self._batch
        resetting = self._prev_done
        self.task.kernels.step_many(batch.records, a, batch.p, batch.cfg, resetting, batch.obs,
                                    batch.out, batch.codes)
        out = batch.out
        # One copy of every output row (as bytes: a structured copy is slower); each info
        # entry is a column of it (a resetting env was not stepped: its row is zero, as
        # SyncVectorEnv's would be).
        raw = batch.out_bytes.copy()
        any_resetting = resetting.any()
        if any_resetting:
            raw[resetting] = 0
        rows = raw.view(out.dtype).reshape(self.num_envs)
        rewards = rows["reward"].copy()
        terminated = batch.codes > 0
        if any_resetting:
            terminated &= ~resetting  # a resetting env was not stepped
        batch.steps += 1
        truncated = batch.steps >= self.max_episode_steps
        running = ~resetting
        info: dict[str, Any] = {}
        for name, mask_name in self._info_keys:
            info[name] = rows[name]
            info[mask_name] = running
        if terminated.any():
            info["termination"] = batch.reasons(terminated)
            info["_termination"] = terminated.copy()
        if any_resetting:
            indices = np.flatnonzero(resetting)
            batch.start(indices, [self._rng(i) for i in indices], [{}] * len(indices))
            truncated[resetting] = False
        if self._randomized:
            info["disturbance"] = batch.vector_report()
            info["_disturbance"] = np.ones(self.num_envs, dtype=bool)
        batch.returns += rewards
        self._prev_done = terminated | truncated
        return batch.obs.copy(), rewards, terminated, truncated, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per sub-env (costly for large ``num_envs``)."""
        if self.render_mode is None:
            warn_no_render_mode(self.task.env_id)
            return None
        if not self._reset_called:
            raise ResetNeeded("call reset() before render()")
        if self._renderers is None:
            from ..rendering import DrubbleRenderer

            self._renderers = [DrubbleRenderer("rgb_array", fps=self.metadata["render_fps"],
                                               **self.task.renderer_options())
                               for _ in range(self.num_envs)]
        batch = self._batch
        frames = []
        for i, renderer in enumerate(self._renderers):
            hud = HudValues(int(batch.steps[i]), 0.0, float(batch.returns[i]),
                            batch.out[i] if batch.steps[i] else None)
            scene = self.task.scene(batch.records[i], batch.plants[i], hud)
            scene["hud"] = f"env {i}   {scene.get('hud', '')}"
            frames.append(renderer.draw(**scene))
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        for renderer in self._renderers or []:
            renderer.close()
        self._renderers = None
