"""Recording episodes as a Minari dataset without Minari's ``DataCollector``.

:class:`EpisodeRecorder` is a ``gymnasium.Wrapper`` that keeps every step's observation,
action, reward and end flags in memory, per episode, with the episode's reset seed and
options; :meth:`EpisodeRecorder.save` writes them with ``minari.create_dataset_from_buffers``.
(Minari's ``DataCollector`` would do the same but needs ``jax`` to append steps.) An
episode that is left before it ends (a new ``reset``, or ``save``) is kept and marked
truncated at its last step, as Minari's collector does; an episode without a step is
dropped.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["EpisodeRecorder"]


class EpisodeRecorder(gym.Wrapper):
    """Keeps the episodes stepped through it for a Minari dataset.

    Args:
        env: the env (made with ``gymnasium.make``, so that it has a spec).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if env.spec is None:
            raise ValueError("the env must come from gymnasium.make (it needs a spec)")
        self.episodes: list[dict[str, Any]] = []
        self._current: dict[str, Any] | None = None

    def end_episode(self) -> None:
        """Keep the episode in progress (truncated at its last step; dropped if it has no
        step); the next step needs a ``reset``."""
        ep = self._current
        self._current = None
        if ep is None or not ep["actions"]:
            return
        if not ep["terminations"][-1]:
            ep["truncations"][-1] = True
        self.episodes.append(ep)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self.end_episode()
        obs, info = self.env.reset(seed=seed, options=options)
        self._current = {"seed": seed, "options": options, "observations": [np.array(obs)],
                         "actions": [], "rewards": [], "terminations": [], "truncations": []}
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._current is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        ep = self._current
        ep["observations"].append(np.array(obs))
        ep["actions"].append(np.asarray(action, dtype=self.action_space.dtype).copy())
        ep["rewards"].append(float(reward))
        ep["terminations"].append(bool(terminated))
        ep["truncations"].append(bool(truncated))
        if terminated or truncated:
            self.end_episode()
        return obs, reward, terminated, truncated, info

    @property
    def num_episodes(self) -> int:
        """Episodes recorded so far (the one in progress not counted)."""
        return len(self.episodes)

    def save(self, dataset_id: str, **metadata: Any) -> Any:
        """Write the recorded episodes as the Minari dataset ``dataset_id`` and return it.

        ``metadata`` goes to ``minari.create_dataset_from_buffers`` (``algorithm_name``,
        ``description``, ``ref_min_score``, ``ref_max_score``, ``author``, ...)."""
        import minari
        from minari.data_collector import EpisodeBuffer

        self.end_episode()
        if not self.episodes:
            raise ValueError("no episode was recorded")
        buffers = []
        for i, ep in enumerate(self.episodes):
            options = None if ep["options"] is None else {
                k: (list(v) if isinstance(v, tuple) else v) for k, v in ep["options"].items()}
            buffers.append(EpisodeBuffer(
                id=i, seed=ep["seed"], options=options,
                observations=np.stack(ep["observations"]),
                actions=np.stack(ep["actions"]),
                rewards=list(ep["rewards"]), terminations=list(ep["terminations"]),
                truncations=list(ep["truncations"])))
        spec = self.env.spec
        return minari.create_dataset_from_buffers(
            dataset_id, buffers, env=spec, eval_env=spec,
            observation_space=self.observation_space, action_space=self.action_space,
            **metadata)
