"""The PettingZoo ``ParallelEnv`` over a two-player task's single env.

The task's env is built with no partner of its own and stepped with both
players' actions (:meth:`~drubble_gym.shell.partner.PartnerEnv.step_both`):
``player_0`` is the env's own player, ``player_1`` its partner. Each agent's
observation and action are that player's (the task's docstring: in Volley
player 1's are mirrored so that it sees its half on the left). Both agents
end together, when the game does.

The episode's length is the task's ``time_limit`` (seconds of game time) or, as
PettingZoo's own envs take it, ``max_cycles`` (steps); give one of them. The AEC
form (:func:`aec_form`) checks each agent's action on the step that gives it: a
refused action raises ``ValueError`` there and the env stays as it was.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from ..shell.partner import PartnerEnv, checked_player_actions

__all__ = ["AGENTS", "TwoPlayerParallelEnv", "aec_form"]

AGENTS = ("player_0", "player_1")


class TwoPlayerParallelEnv(ParallelEnv):
    """Both players of a two-player task as PettingZoo agents (module docstring)."""

    env_class: ClassVar[type[PartnerEnv]]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"],
                                          "name": "", "is_parallelizable": True,
                                          "render_fps": 50}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        keyword = self.env_class.partner_keyword
        if keyword in kwargs:
            raise ValueError(f"{keyword}= is not a keyword of the multi-agent form: both "
                             f"players are agents")
        if "max_cycles" in kwargs:
            kwargs = self._with_max_cycles(kwargs)
        self.env = self.env_class(render_mode=render_mode, **{keyword: None}, **kwargs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.env.metadata["render_fps"]}
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._observation_space = self.env.observation_space
        self._action_space = self.env.action_space

    @classmethod
    def _with_max_cycles(cls, kwargs: dict[str, Any]) -> dict[str, Any]:
        """``kwargs`` with ``max_cycles`` (steps) turned into the task's ``time_limit``."""
        kwargs = dict(kwargs)
        cycles = kwargs.pop("max_cycles")
        if "time_limit" in kwargs:
            raise ValueError("give max_cycles (steps) or time_limit (seconds), not both: "
                             "they are two names of the episode's length")
        if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
            raise ValueError(f"max_cycles must be a positive integer (steps), got {cycles!r}")
        step_time = cls.env_class.task_class.from_kwargs(**kwargs).step_time
        kwargs["time_limit"] = int(cycles) * step_time
        return kwargs

    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._action_space

    def _check_agent(self, agent: Any) -> None:
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; the agents are {list(AGENTS)}")

    def _observations(self, obs0: np.ndarray) -> dict[str, np.ndarray]:
        return {"player_0": obs0, "player_1": self.env.partner_observation}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        # The task's options pass through checked; other keys are ignored, as PettingZoo's
        # API test expects of a parallel env (it resets with options={"options": 1}).
        known = {k: v for k, v in (options or {}).items() if k in self.env.task.reset_options}
        obs0, _ = self.env.reset(seed=seed, options=known)
        self.agents = list(AGENTS)
        return self._observations(obs0), {agent: {} for agent in AGENTS}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise ValueError("the game is over (no agents left): call reset()")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict of agent name -> action, "
                            f"got {type(actions).__name__}")
        unknown = set(actions) - set(AGENTS)
        if unknown:
            raise ValueError(f"unknown agent(s) {sorted(unknown, key=str)} in actions; the "
                             f"agents are {list(AGENTS)}")
        missing = [agent for agent in AGENTS if agent not in actions]
        if missing:
            raise ValueError(f"missing action(s) for {missing}: every live agent acts each step")
        try:
            obs0, reward, terminated, truncated, info = self.env.step_both(
                actions["player_0"], actions["player_1"])
        except ValueError:  # refused, nothing changed: name the agent whose action it was
            for agent in AGENTS:
                checked_player_actions(actions[agent], None, f"the action of {agent}")
            raise
        rewards = {"player_0": float(reward), "player_1": float(info["reward_partner"])}
        infos = {agent: dict(info) for agent in AGENTS}
        observations = self._observations(obs0)
        terminations = {agent: bool(terminated) for agent in AGENTS}
        truncations = {agent: bool(truncated) for agent in AGENTS}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    def state(self) -> np.ndarray:
        """Both players' observations side by side (player 0's, then player 1's)."""
        return np.concatenate([self.env._batch.obs[0], self.env.partner_observation])


class _CheckedParallelToAEC(parallel_to_aec_wrapper):
    """PettingZoo's AEC form of a parallel env, with each live agent's action checked on
    the step that gives it (PettingZoo's own stores it and steps the parallel env only on
    the last agent's turn, so a bad first action would surface, and stay, there)."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            checked_player_actions(action, None, f"the action of {agent}")
        super().step(action)


def aec_form(par_env: TwoPlayerParallelEnv) -> AECEnv:
    """The AEC form of ``par_env`` (as ``pettingzoo.utils.parallel_to_aec``, order enforced),
    refusing a bad action on the step that gives it."""
    return OrderEnforcingWrapper(_CheckedParallelToAEC(par_env))
