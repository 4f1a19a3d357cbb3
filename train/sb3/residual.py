"""Residual RL on `Drubble-v0`: the applied action is LQR's plus the policy's.

At every step the env receives ``clip(lqr(obs) + scale * a, low, high)``,
where ``lqr`` is the :class:`~drubble_gym.controllers.LQRController` of the
env's nominal plant and target, ``obs`` the observation the policy acted on
and ``a`` the policy's action. The policy sees the unchanged observation; a
zero policy is exactly the LQR controller. Three forms of the same wrapper:

* :class:`ResidualLQRWrapper`: a ``gymnasium.Wrapper`` of one env (for
  ``make_vec_env``/``DummyVecEnv``, evaluation, ``run_episode``);
* :class:`ResidualLQRVectorWrapper`: a ``gymnasium.vector.VectorWrapper`` of a
  native vector env (``gym.make_vec``), the LQR law batched over the envs;
* :class:`ResidualLQRVecEnvWrapper`: an SB3 ``VecEnvWrapper`` of any SB3
  ``VecEnv`` (put it *under* ``VecNormalize``, so that LQR sees physical
  observations).

``make_residual`` picks the form for what it is given. The single-env form
calls ``LQRController.act`` itself, so its zero-policy returns are LQR's to
the last bit; the batched forms evaluate the same law for all rows at once,
which can differ from it in the last bits of an action.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

from drubble_gym.controllers import LQRController


def _check_scale(scale: float) -> float:
    if isinstance(scale, bool) or not isinstance(scale, (int, float, np.floating)):
        raise TypeError(f"scale must be a number, got {scale!r}")
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale must be positive and finite, got {scale!r}")
    return float(scale)


def lqr_for(env: Any) -> LQRController:
    """The LQR controller of a Drubble env, a wrapper of one, or a native vector env."""
    base = getattr(env, "unwrapped", env)
    task = getattr(base, "task", None)
    if task is None or not hasattr(task, "target_y"):
        raise TypeError(f"residual LQR needs a Drubble-v0 env, got {type(base).__name__}")
    return LQRController(task.params, task.target_x, task.target_y, task.dt,
                         physical_actions=task.physical_actions)


def batched_lqr(lqr: LQRController, obs: np.ndarray) -> np.ndarray:
    """``lqr.act`` for every row of ``obs`` (N, 8) at once, as float32 (N, 4)."""
    x = np.asarray(obs, dtype=np.float64) - lqr.state_star
    a = np.clip(lqr.action_star - x @ lqr.gain.T, -1.0, 1.0)
    if lqr.physical_actions:
        a = a * lqr._q_max
    return a.astype(np.float32)


class ResidualLQRWrapper(gym.Wrapper):
    """One Drubble env whose action is added to its LQR controller's (see the module)."""

    def __init__(self, env: gym.Env, scale: float = 1.0) -> None:
        super().__init__(env)
        self.scale = _check_scale(scale)
        self.lqr = lqr_for(env)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        applied = self.applied(action)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        self._obs = obs
        info["residual_action"] = np.asarray(action, dtype=np.float32)
        return obs, reward, terminated, truncated, info

    def applied(self, action: Any) -> np.ndarray:
        """The action the env receives for the policy's ``action`` now."""
        space = self.env.action_space
        a = np.asarray(action, dtype=np.float32)
        if a.shape != space.shape:
            raise ValueError(f"action must have shape {space.shape}, got {a.shape}")
        return np.clip(self.lqr.act(self._obs) + self.scale * a, space.low, space.high)


class ResidualLQRVectorWrapper(VectorWrapper):
    """A native Drubble vector env whose actions are added to LQR's (batched).

    ``lqr`` is the controller whose law is added (default: ``lqr_for(env)``); the
    training's evaluations pass the one of the SB3 wrapper they evaluate for.
    """

    def __init__(self, env: VectorEnv, scale: float = 1.0,
                 lqr: LQRController | None = None) -> None:
        super().__init__(env)
        self.scale = _check_scale(scale)
        self.lqr = lqr_for(env) if lqr is None else lqr
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        if self._obs is None or "reset_mask" not in (kwargs.get("options") or {}):
            self._obs = obs.copy()
        else:
            mask = kwargs["options"]["reset_mask"]
            self._obs[mask] = obs[mask]
        return obs, info

    def step(self, actions: Any) -> tuple[Any, ...]:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        space = self.env.single_action_space
        a = np.asarray(actions, dtype=np.float32)
        applied = np.clip(batched_lqr(self.lqr, self._obs) + self.scale * a, space.low, space.high)
        obs, rewards, terminated, truncated, info = self.env.step(applied)
        self._obs = obs.copy()
        return obs, rewards, terminated, truncated, info


def _vec_env_wrapper_base():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return VecEnvWrapper


class ResidualLQRVecEnvWrapper(_vec_env_wrapper_base()):
    """An SB3 ``VecEnv`` of Drubble envs whose actions are added to LQR's (batched).

    SB3 ``VecEnv`` s autoreset in the same step, so the observation a step
    returns is the one the next action is computed for, also after a reset.
    """

    def __init__(self, venv: Any, scale: float = 1.0) -> None:
        super().__init__(venv)
        self.scale = _check_scale(scale)
        target = venv.get_attr("unwrapped", indices=[0])[0]
        self.lqr = lqr_for(target)
        self._obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = np.asarray(actions, dtype=np.float32)
        low, high = self.action_space.low, self.action_space.high
        self.venv.step_async(np.clip(batched_lqr(self.lqr, self._obs) + self.scale * a,
                                     low, high))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


def zero_action_head(model: Any) -> None:
    """Zero the last layer of an SB3 actor, so that its deterministic action is 0.

    For a residual policy this makes the untrained policy exactly LQR. Works
    for on-policy Gaussian policies (``policy.action_net``) and for SAC/TD3
    actors (``actor.mu``); other policies raise ``TypeError``.
    """
    import torch

    policy = model.policy
    head = getattr(policy, "action_net", None)
    if head is None and hasattr(policy, "actor"):
        head = getattr(policy.actor, "mu", None)
        if isinstance(head, torch.nn.Sequential):  # TD3: the whole MLP, then Tanh
            head = [m for m in head if isinstance(m, torch.nn.Linear)][-1]
    if not isinstance(head, torch.nn.Linear):
        raise TypeError(f"no linear action head found in {type(policy).__name__}")
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
    if hasattr(policy, "actor_target"):
        policy.actor_target.load_state_dict(policy.actor.state_dict())


def make_residual(env: Any, scale: float = 1.0) -> Any:
    """Wrap a single env, a native vector env or an SB3 ``VecEnv`` for residual LQR."""
    from stable_baselines3.common.vec_env import VecEnv

    if isinstance(env, VecEnv):
        return ResidualLQRVecEnvWrapper(env, scale)
    if isinstance(env, VectorEnv):
        return ResidualLQRVectorWrapper(env, scale)
    if isinstance(env, gym.Env):
        return ResidualLQRWrapper(env, scale)
    raise TypeError(f"cannot make a residual env of {type(env).__name__}")
