"""A mirror-symmetric actor-critic policy for tasks with a mirror symmetry.

``Drubble-v0`` is exactly symmetric about the vertical through its target:
flipping the player's position and tilt and their rates, and the run force and
wrist moment with them, maps every trajectory to another with the same rewards
(:meth:`drubble_gym.envs.drubble.DrubbleTask.mirror_symmetry`). An unconstrained
MLP policy does not know that: its held posture can drift to either side of the
target, since the reward changes little along that direction.
:class:`MirrorSymmetricPolicy` makes the symmetry exact: its action mean is
``(f(o) + S_a f(M o)) / 2`` and its value ``(V(o) + V(M o)) / 2``, ``M`` the
observation's mirror and ``S_a`` the action's signs, so the mirrored observation
always gets the mirrored action and the same value. The networks are SB3's own
(``MlpPolicy``'s); both halves go through them in one batch.

With ``VecNormalize`` the policy sees normalized observations, in which the
mirror about the raw centre is ``o -> s * o + offset``; :class:`MirrorSync`
keeps ``offset`` equal to the one of the training env's current statistics
(after every env step), and the offset is saved with the model (a buffer of the
policy), so a saved model and its saved statistics agree. Observations clipped
by ``VecNormalize`` are mirrored after the clip.

``python -m train`` uses it for ``policy: MirrorSymmetricPolicy`` in a
hyperparameter entry; it fills in the env's signs and centre itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy

__all__ = ["POLICY_NAME", "MirrorSymmetricPolicy", "MirrorSync", "mirror_policy_kwargs"]

#: the ``policy:`` name of the hyperparameter files
POLICY_NAME = "MirrorSymmetricPolicy"


def _signs(values: Sequence[float], size: int, what: str) -> np.ndarray:
    signs = np.asarray(values, dtype=np.float64)
    if signs.shape != (size,) or not np.all(np.isin(signs, (-1.0, 1.0))):
        raise ValueError(f"{what} must be {size} signs (each 1 or -1), not {values!r}")
    return signs


class MirrorSymmetricPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` made equivariant under a mirror (see the module docstring).

    :param observation_signs: per observation entry, -1 where the mirror flips it,
        1 where it keeps it.
    :param observation_centre: the raw observation the mirror keeps fixed (only its
        flipped entries matter: the mirror maps ``o_i`` to ``2 c_i - o_i`` there).
    :param action_signs: per action entry, -1 where the mirror flips it.

    The other arguments are ``ActorCriticPolicy``'s; the action space must be a Box
    with a diagonal Gaussian (no gSDE).
    """

    def __init__(self, observation_space, action_space, lr_schedule, *args: Any,
                 observation_signs: Sequence[float] = (), observation_centre: Sequence[float] = (),
                 action_signs: Sequence[float] = (), **kwargs: Any) -> None:
        if kwargs.get("use_sde", False):
            raise ValueError("MirrorSymmetricPolicy takes a diagonal Gaussian, not use_sde")
        obs_dim = int(np.prod(observation_space.shape))
        act_dim = int(np.prod(action_space.shape))
        obs_signs = _signs(observation_signs, obs_dim, "observation_signs")
        act_signs = _signs(action_signs, act_dim, "action_signs")
        centre = np.asarray(observation_centre, dtype=np.float64)
        if centre.shape != (obs_dim,) or not np.all(np.isfinite(centre)):
            raise ValueError(f"observation_centre must be {obs_dim} finite numbers, "
                             f"not {observation_centre!r}")
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError("MirrorSymmetricPolicy needs a Box action space "
                             f"(a diagonal Gaussian), not {action_space}")
        self.raw_centre = centre
        self._raw_signs = obs_signs  # the buffer's float64 values, for set_normalization
        self.register_buffer("observation_signs", th.as_tensor(obs_signs, dtype=th.float32))
        self.register_buffer("action_signs", th.as_tensor(act_signs, dtype=th.float32))
        # o -> signs * o + mirror_offset; without normalization the raw mirror
        self.register_buffer("mirror_offset",
                             th.as_tensor((1.0 - obs_signs) * centre, dtype=th.float32))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(observation_signs=self.observation_signs.tolist(),
                    observation_centre=self.raw_centre.tolist(),
                    action_signs=self.action_signs.tolist())
        return data

    def set_normalization(self, mean: np.ndarray | None, std: np.ndarray | None) -> None:
        """Make the mirror act on observations normalized as ``(o - mean) / std``
        (``None``: raw observations)."""
        signs = self._raw_signs
        offset = (1.0 - signs) * self.raw_centre
        if mean is not None:
            offset = ((signs - 1.0) * np.asarray(mean) + offset) / np.asarray(std)
        self.mirror_offset.copy_(th.as_tensor(offset, dtype=th.float32))

    def mirror_observation(self, obs: th.Tensor) -> th.Tensor:
        return obs * self.observation_signs + self.mirror_offset

    def _both(self, obs: th.Tensor) -> th.Tensor:
        obs = obs.float().reshape(obs.shape[0], -1)
        return th.cat([obs, self.mirror_observation(obs)])

    def _mean(self, both: th.Tensor) -> th.Tensor:
        features = super().extract_features(both, self.pi_features_extractor)
        mean = self.action_net(self.mlp_extractor.forward_actor(features))
        n = both.shape[0] // 2
        return 0.5 * (mean[:n] + self.action_signs * mean[n:])

    def _value(self, both: th.Tensor) -> th.Tensor:
        features = super().extract_features(both, self.vf_features_extractor)
        values = self.value_net(self.mlp_extractor.forward_critic(features))
        n = both.shape[0] // 2
        return 0.5 * (values[:n] + values[n:])

    def _distribution(self, mean: th.Tensor) -> Distribution:
        return self.action_dist.proba_distribution(mean, self.log_std)

    def forward(self, obs: th.Tensor, deterministic: bool = False
                ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        both = self._both(obs)
        distribution = self._distribution(self._mean(both))
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), self._value(both), log_prob

    def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor
                         ) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        both = self._both(obs)
        distribution = self._distribution(self._mean(both))
        return self._value(both), distribution.log_prob(actions), distribution.entropy()

    def get_distribution(self, obs: th.Tensor) -> Distribution:
        return self._distribution(self._mean(self._both(obs)))

    def predict_values(self, obs: th.Tensor) -> th.Tensor:
        return self._value(self._both(obs))


class MirrorSync(BaseCallback):
    """After every env step: the policy's mirror follows the training env's
    ``VecNormalize`` statistics (a no-op without observation normalization)."""

    def _sync(self) -> None:
        policy = self.model.policy
        vn = self.model.get_vec_normalize_env()
        if vn is None or not vn.norm_obs:
            policy.set_normalization(None, None)
        else:
            policy.set_normalization(vn.obs_rms.mean, np.sqrt(vn.obs_rms.var + vn.epsilon))

    def _on_training_start(self) -> None:
        self._sync()

    def _on_step(self) -> bool:
        self._sync()
        return True


def mirror_policy_kwargs(env) -> dict[str, list[float]]:
    """The ``observation_signs``, ``observation_centre`` and ``action_signs`` of an
    env whose task declares a mirror symmetry (``ValueError`` otherwise)."""
    # an observation history's mirror (drubble_gym.wrappers), else the task's
    mirror = getattr(env, "mirror_symmetry", None)
    if mirror is None:
        mirror = getattr(getattr(env.unwrapped, "task", None), "mirror_symmetry", None)
    symmetry = mirror() if mirror is not None else None
    if symmetry is None:
        raise ValueError(f"{env.spec.id if env.spec else env} declares no mirror symmetry; "
                         f"{POLICY_NAME} needs one")
    return {"observation_signs": list(map(float, symmetry.observation_signs)),
            "observation_centre": list(map(float, symmetry.observation_centre)),
            "action_signs": list(map(float, symmetry.action_signs))}
