"""Residual LQR (train/sb3/residual.py): a zero policy is exactly the LQR controller."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401
from drubble_gym.controllers import LQRController, ZeroController
from train.profiles.episodes import mean_return
from train.sb3.residual import (
    ResidualLQRVecEnvWrapper,
    ResidualLQRVectorWrapper,
    ResidualLQRWrapper,
    batched_lqr,
    make_residual,
    zero_action_head,
)

pytest.importorskip("stable_baselines3")

SEEDS = range(6)


def test_zero_policy_reproduces_lqr_returns_exactly():
    env = gym.make("Drubble-v0")
    lqr_mean, _, lqr_returns = mean_return(env, LQRController.from_env(env), SEEDS)
    res = ResidualLQRWrapper(gym.make("Drubble-v0"))
    _, _, zero_returns = mean_return(res, ZeroController(), SEEDS)
    assert zero_returns == lqr_returns  # bit for bit
    assert lqr_mean > 400  # LQR holds the seat on these starts
    # ... and a non-zero residual changes the outcome
    _, _, pushed = mean_return(ResidualLQRWrapper(gym.make("Drubble-v0"), scale=0.5),
                               _Constant([0.5, 0, 0, 0]), SEEDS)
    assert np.mean(pushed) < lqr_mean - 10


class _Constant:
    def __init__(self, a):
        self.a = np.asarray(a, dtype=np.float32)

    def act(self, obs):
        return self.a

    def reset(self):
        pass


def test_applied_action_is_clipped_sum():
    res = ResidualLQRWrapper(gym.make("Drubble-v0"), scale=2.0)
    obs, _ = res.reset(seed=0)
    a = np.array([0.4, -0.9, 0.0, 1.0], dtype=np.float32)
    expected = np.clip(res.lqr.act(obs) + 2.0 * a, -1, 1)
    np.testing.assert_array_equal(res.applied(a), expected)
    with pytest.raises(ValueError, match="shape"):
        res.applied(np.zeros(3))
    with pytest.raises(ValueError, match="scale"):
        ResidualLQRWrapper(gym.make("Drubble-v0"), scale=0.0)
    with pytest.raises(TypeError, match="Drubble-v0"):
        make_residual(gym.make("Pendulum-v1"))


def test_batched_lqr_matches_act():
    lqr = LQRController()
    obs = np.random.default_rng(0).normal(lqr.state_star, 0.3, size=(50, 8)).astype(np.float32)
    batch = batched_lqr(lqr, obs)
    single = np.stack([lqr.act(o) for o in obs])
    np.testing.assert_allclose(batch, single, atol=1e-6)


def _lqr_returns_single(n):
    env = gym.make("Drubble-v0")
    return np.array(mean_return(env, LQRController.from_env(env), range(n))[2])


def test_vector_and_vecenv_forms_reproduce_lqr():
    n = 6
    expected = _lqr_returns_single(n)
    # native vector env, zero residual, episodes from reset(seed=0..n-1)
    venv = make_residual(gym.make_vec("Drubble-v0", num_envs=n))
    assert isinstance(venv, ResidualLQRVectorWrapper)
    venv.reset(seed=list(range(n)))
    total, alive = np.zeros(n), np.ones(n, dtype=bool)
    while alive.any():
        _, r, term, trunc, _ = venv.step(np.zeros((n, 4), dtype=np.float32))
        total += np.where(alive, r, 0.0)
        alive &= ~(term | trunc)
    np.testing.assert_allclose(total, expected, rtol=1e-6)
    # SB3 VecEnv over the native vector env: the episode records are LQR's returns
    from train.sb3.vec_env import make_native_vec_env

    sb3_env = make_residual(make_native_vec_env("Drubble-v0", n_envs=n, seed=0))
    assert isinstance(sb3_env, ResidualLQRVecEnvWrapper)
    sb3_env.reset()
    episodes = {}
    while len(episodes) < n:
        _, _, dones, infos = sb3_env.step(np.zeros((n, 4), dtype=np.float32))
        for i in np.flatnonzero(dones):
            episodes.setdefault(i, infos[i]["episode"]["r"])
    np.testing.assert_allclose([episodes[i] for i in range(n)], expected, rtol=1e-6)


@pytest.mark.parametrize("algo", ["PPO", "TD3", "SAC"])
def test_zero_action_head_gives_zero_actions(algo):
    import stable_baselines3 as sb3

    from train.sb3.vec_env import make_native_vec_env

    venv = make_residual(make_native_vec_env("Drubble-v0", n_envs=2, seed=0))
    model = getattr(sb3, algo)("MlpPolicy", venv, device="cpu", seed=0)
    obs = venv.reset()
    before, _ = model.predict(obs, deterministic=True)
    assert np.abs(before).max() > 0
    zero_action_head(model)
    after, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(after, np.zeros_like(after))
