"""Controllers in drubble_gym.controllers on the real Drubble-v0 env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401  (registers the env ids)
from drubble_gym.controllers import (
    Controller,
    LQRController,
    PDController,
    PolicyController,
    RandomController,
    ZeroController,
)
from train.profiles.episodes import mean_return, run_episode

SEEDS = [0, 1, 2]


@pytest.fixture(scope="module")
def env():
    e = gym.make("Drubble-v0")
    yield e
    e.close()


def _lqr(env):
    u = env.unwrapped
    return LQRController(params=u.params, target_x=u.target_x, target_y=u.target_y, dt=u.dt)


def _untrained_policy(env):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Drubble-v0")]))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, device="cpu",
                policy_kwargs={"net_arch": [8]}, seed=0)
    return PolicyController(model, venv)


def _controllers(env):
    u = env.unwrapped
    return {
        "zero": ZeroController(),
        "random": RandomController(seed=0),
        "pd": PDController(params=u.params, target_x=u.target_x, target_y=u.target_y),
        "lqr": _lqr(env),
        "policy": _untrained_policy(env),
    }


@pytest.mark.parametrize("name", ["zero", "random", "pd", "lqr", "policy"])
def test_each_controller_runs_a_full_episode(env, name):
    ctrl = _controllers(env)[name]
    assert isinstance(ctrl, Controller)
    obs, _ = env.reset(seed=0)
    ctrl.reset()
    steps = 0
    while True:
        a = ctrl.act(obs)
        assert a.shape == (4,) and np.all(np.isfinite(a))
        assert np.all(np.abs(a) <= 1.0 + 1e-6), a
        obs, r, terminated, truncated, info = env.step(a)
        steps += 1
        if terminated or truncated:
            break
    assert truncated or "termination" in info
    if name in ("pd", "lqr"):
        assert truncated and not terminated and steps == 500


def test_zero_controller_is_zero():
    a = ZeroController().act(np.ones(8, dtype=np.float32))
    assert a.dtype == np.float32 and np.array_equal(a, np.zeros(4))


def test_random_controller_is_seeded():
    obs = np.zeros(8, dtype=np.float32)
    a = [RandomController(seed=3).act(obs) for _ in range(2)]
    b = RandomController(seed=4).act(obs)
    assert np.array_equal(a[0], a[1])
    assert not np.array_equal(a[0], b)
    c = RandomController(seed=3)
    first = c.act(obs)
    c.act(obs)
    c.reset(seed=3)
    assert np.array_equal(c.act(obs), first)


def test_pd_holds_the_seat_at_the_target(env):
    u = env.unwrapped
    pd_ctrl = PDController(params=u.params, target_x=u.target_x, target_y=u.target_y)
    ep = run_episode(env, pd_ctrl, seed=0)
    assert ep["truncated"] and ep["seat_error"][-100:].max() < 0.1
    # the documented hand tuning measured ~450 on the benchmark seeds
    mean, _, _ = mean_return(env, pd_ctrl, SEEDS)
    assert mean > 400


def test_pd_set_point_is_a_static_equilibrium_at_the_target(env):
    from drubble_gym import dynamics

    p = env.unwrapped.params
    c = PDController(params=p)
    s = np.array([0.0, c.y_set, c.l_set, 0.0, 0, 0, 0, 0])
    q = c.act(s) * p.q_max
    acc = dynamics.accelerations(s, q, p)
    assert np.abs(acc).max() < 1e-6
    assert c.y_set + p.d + c.l_set == pytest.approx(3.2)


def test_lqr_holds_the_equilibrium_start_within_1cm(env):
    ctrl = _lqr(env)
    s0 = _lqr_equilibrium(env, ctrl)
    ep = run_episode(env, ctrl, options={"state": s0})
    assert ep["truncated"] and not ep["terminated"]
    assert ep["seat_error"].max() < 0.01


def _lqr_equilibrium(env, ctrl):
    """The state LQR regulates to: seat at the target, at rest."""
    s = np.asarray(ctrl.state_star, dtype=np.float64)
    p = env.unwrapped.params
    seat_y = s[1] + p.d + s[2] * np.cos(s[3])
    assert seat_y == pytest.approx(3.2) and np.all(s[4:] == 0)
    return s


def test_lqr_beats_zero_by_a_wide_margin(env):
    lqr_mean, _, _ = mean_return(env, _lqr(env), SEEDS)
    zero_mean, _, _ = mean_return(env, ZeroController(), SEEDS)
    assert lqr_mean > zero_mean + 250
    assert lqr_mean > 380


def test_policy_controller_normalizes_like_vecnormalize(env):
    ctrl = _untrained_policy(env)
    vn = ctrl.vecnormalize
    vn.obs_rms.mean = np.arange(8, dtype=np.float64)
    vn.obs_rms.var = np.full(8, 4.0)
    obs = np.ones(8, dtype=np.float32)
    expected = np.clip((obs - vn.obs_rms.mean) / np.sqrt(4.0 + vn.epsilon),
                       -vn.clip_obs, vn.clip_obs)
    assert np.allclose(ctrl.normalize(obs), expected, atol=1e-6)
    a1, a2 = ctrl.act(obs), ctrl.act(obs)
    assert np.array_equal(a1, a2)  # deterministic by default


def test_policy_controller_bad_files(tmp_path):
    from drubble_gym.controllers.policy import load_vecnormalize_stats

    with pytest.raises(FileNotFoundError, match="model file not found"):
        PolicyController(tmp_path / "nope.zip")
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="corrupt"):
        PolicyController(bad)
    badpkl = tmp_path / "vn.pkl"
    badpkl.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="corrupt"):
        load_vecnormalize_stats(badpkl)


def test_one_map_of_controller_names():
    """The benchmark, the two-player envs' opponent/partner and the training profiles all
    look a name up in drubble_gym.controllers.registry."""
    import gymnasium as gym

    from drubble_gym.benchmark import BUILTIN
    from drubble_gym.controllers.registry import CONTROLLERS, PARTNER_NAMES
    from drubble_gym.controllers.volley_ai import DoubleAIController, VolleyAIController
    from train.profiles.registry import PROFILES

    assert BUILTIN is CONTROLLERS and set(PARTNER_NAMES) <= set(CONTROLLERS)
    for profile in PROFILES.values():
        assert set(profile.controllers) <= set(CONTROLLERS), profile.env_id
    volley = gym.make("DrubbleVolley-v0", opponent="game_ai")
    assert isinstance(volley.unwrapped.partner, VolleyAIController)
    assert isinstance(CONTROLLERS["game_ai"](volley), VolleyAIController)
    double = gym.make("DrubbleDouble-v0", partner="game_ai")
    assert isinstance(double.unwrapped.partner, DoubleAIController)
    with pytest.raises(ValueError, match=r"\['agent', 'game_ai', 'random', 'zero'\]"):
        gym.make("DrubbleVolley-v0", opponent="lqr")  # a name, but not a two-player one


def test_a_named_partner_of_a_vector_env_acts_for_one_player():
    import gymnasium as gym

    venv = gym.make_vec("DrubbleVolley-v0", num_envs=3, opponent="random")
    assert venv.unwrapped.partner.action_dim == 4
    venv.reset(seed=0)
    venv.step(np.zeros((3, 4)))
    venv.close()
