"""Tests of the single environments registered by drubble_gym (Gymnasium API, physics contract)."""

from __future__ import annotations

import math
import os
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import DISTURBED, ENV_IDS, partner_kwargs
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector.utils import batch_space

import drubble_gym
from drubble_gym.envs import drubble as drubble_module

# Ids built on the no-ball stool env (8-number state, TERMINATION_REASONS of drubble.py).
STOOL_IDS = [env_id for env_id in ENV_IDS
             if gym.registry[env_id].entry_point == "drubble_gym.envs.drubble:DrubbleEnv"]

KWARG_SETS = [pytest.param({}, id="nominal"), pytest.param(DISTURBED, id="disturbed")]


def test_the_package_registers_drubble_v0():
    assert "Drubble-v0" in ENV_IDS
    assert "Drubble-v0" in STOOL_IDS
    spec = gym.registry["Drubble-v0"]
    # The env truncates itself (one owner of the episode length): no TimeLimit from the registry.
    assert spec.max_episode_steps is None
    assert gym.make("Drubble-v0").unwrapped.task.episode_steps == 500
    assert spec.vector_entry_point == "drubble_gym.envs.drubble:DrubbleVectorEnv"


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def _assert_same_info(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:  # assert_equal: NaN equals NaN, arrays compared element-wise
        np.testing.assert_equal(a[key], b[key], err_msg=key)


#: The ids whose episodes are games of several points: random actions lose them point by
#: point (each a serve and a flight, about 400 steps against the computer player), so an
#: episode takes some 1700 steps where a one-player task's ball drops within a few hundred.
LONG_GAME_IDS = ("DrubbleVolley-v0",)


def _random_episode_bound(env_id: str, one_player_steps: int) -> int:
    """Steps within which random actions end an episode (``one_player_steps`` for the
    one-player tasks, 2500 for the :data:`LONG_GAME_IDS`)."""
    return 2500 if env_id in LONG_GAME_IDS else one_player_steps


def _make(env_id: str, **kwargs) -> gym.Env:
    return gym.make(env_id, **kwargs)


def _assert_same_step(a: tuple, b: tuple) -> None:
    obs_a, rew_a, term_a, trunc_a, info_a = a
    obs_b, rew_b, term_b, trunc_b, info_b = b
    np.testing.assert_array_equal(obs_a, obs_b)
    assert obs_a.dtype == obs_b.dtype
    np.testing.assert_equal(rew_a, rew_b)
    assert (term_a, trunc_a) == (term_b, trunc_b)
    _assert_same_info(info_a, info_b)


def _rng_state(env: gym.Env) -> dict:
    return env.unwrapped.np_random.bit_generator.state


def _random_actions(env: gym.Env, n: int, seed: int, scale: float = 1.0) -> list[np.ndarray]:
    space = env.action_space
    space.seed(seed)
    return [(space.sample() * scale).astype(space.dtype) for _ in range(n)]


def _state(**values: float) -> np.ndarray:
    """A Drubble-v0 state near the default rest, with some components replaced."""
    rest = drubble_module.dy.equilibrium(drubble_gym.Params())
    s = np.array([0.0, rest[1], rest[2], 0.0, 0.0, 0.0, 0.0, 0.0])
    for i, name in enumerate(("x", "y", "l", "th", "xd", "yd", "ld", "thd")):
        if name in values:
            s[i] = values.pop(name)
    assert not values, values
    return s


# --------------------------------------------------------------------------------------------
# checkers
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_stable_baselines3_env_checker(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env.unwrapped, warn=True)
    env.close()


@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_passive_checker_through_make(env_id, kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = _make(env_id, **kwargs)
        assert isinstance(env.unwrapped, gym.Env)
        # The passive checker is on by default.
        names = []
        wrapper = env
        while isinstance(wrapper, gym.Wrapper):
            names.append(type(wrapper).__name__)
            wrapper = wrapper.env
        assert "PassiveEnvChecker" in names
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        assert isinstance(info, dict)
        for action in _random_actions(env, 10, seed=1):
            obs, reward, terminated, truncated, info = env.step(action)
            assert env.observation_space.contains(obs)
            assert isinstance(reward, float)
            assert isinstance(terminated, bool) and isinstance(truncated, bool)
        env.close()


# --------------------------------------------------------------------------------------------
# determinism and pickling
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_trajectory(env_id, kwargs):
    env_a, env_b = _make(env_id, **kwargs), _make(env_id, **kwargs)
    obs_a, info_a = env_a.reset(seed=42)
    obs_b, info_b = env_b.reset(seed=42)
    np.testing.assert_array_equal(obs_a, obs_b)
    _assert_same_info(info_a, info_b)
    resets = 0
    for action in _random_actions(env_a, _random_episode_bound(env_id, 700), seed=7):
        step_a, step_b = env_a.step(action), env_b.step(action)
        _assert_same_step(step_a, step_b)
        if step_a[2] or step_a[3]:
            resets += 1
            obs_a, _ = env_a.reset()  # unseeded resets continue the seeded stream
            obs_b, _ = env_b.reset()
            np.testing.assert_array_equal(obs_a, obs_b)
    assert resets >= 1


@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_different_seeds_different_starts(env_id, kwargs):
    env = _make(env_id, **kwargs)
    starts = [env.reset(seed=seed)[0] for seed in range(5)]
    for i in range(len(starts)):
        for j in range(i):
            assert not np.array_equal(starts[i], starts[j]), (i, j)
    # An unseeded reset after a seeded one does not repeat the start either.
    first, _ = env.reset(seed=0)
    second, _ = env.reset()
    assert not np.array_equal(first, second)


@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_mid_episode(env_id, kwargs):
    env = _make(env_id, **kwargs)
    env.reset(seed=3)
    actions = _random_actions(env, 120, seed=4)
    for action in actions[:20]:
        env.step(action)
    clone = pickle.loads(pickle.dumps(env))
    assert clone is not env
    np.testing.assert_array_equal(clone.unwrapped.state, env.unwrapped.state)
    for action in actions[20:]:
        step_a, step_b = env.step(action), clone.step(action)
        _assert_same_step(step_a, step_b)
        if step_a[2] or step_a[3]:
            np.testing.assert_array_equal(env.reset()[0], clone.reset()[0])
    env.close()
    clone.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_results_are_not_aliased_to_internal_buffers(env_id):
    env = gym.make(env_id)
    obs0, _ = env.reset(seed=0)
    kept0 = obs0.copy()
    high = env.action_space.high
    obs1, _, _, _, info1 = env.step(high)
    kept1 = obs1.copy()
    kept_info = {k: np.copy(v) for k, v in info1.items()}
    env.step(-high)
    np.testing.assert_array_equal(obs0, kept0)
    np.testing.assert_array_equal(obs1, kept1)
    _assert_same_info(info1, kept_info)
    state = env.unwrapped.state
    state[:] = 0.0  # a copy: writing to it does not touch the env
    assert not np.array_equal(env.unwrapped.state, state)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickle_after_rendering(env_id):
    pytest.importorskip("pygame")
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.render(), frame)
    env.close()
    clone.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_async_vector_env(env_id):
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="async")
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    try:
        assert isinstance(venv, gym.vector.AsyncVectorEnv)
        obs, _ = venv.reset(seed=5)
        ref, _ = sync.reset(seed=5)
        assert obs.shape == (2, *venv.single_observation_space.shape)
        np.testing.assert_array_equal(obs, ref)
        assert not np.array_equal(obs[0], obs[1])
        venv.action_space.seed(0)
        for _ in range(5):
            actions = venv.action_space.sample()
            obs, rewards, terminated, truncated, _ = venv.step(actions)
            ref, ref_rewards, _, _, _ = sync.step(actions)
            np.testing.assert_array_equal(obs, ref)
            np.testing.assert_array_equal(rewards, ref_rewards)
            assert venv.observation_space.contains(obs)
            assert np.all(np.isfinite(rewards))
    finally:
        venv.close()
        sync.close()
    assert venv.closed


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------
def _bad_actions(space: gym.spaces.Box) -> list[tuple[object, str]]:
    shape = space.shape
    good = np.zeros(shape, dtype=np.float32)
    nan, inf, ninf = good.copy(), good.copy(), good.copy()
    nan.flat[0] = np.nan
    inf.flat[-1] = np.inf
    ninf.flat[len(ninf.flat) // 2] = -np.inf
    return [
        (nan, "finite"),
        (inf, "finite"),
        (ninf, "finite"),
        (np.full(shape, np.nan), "finite"),
        (np.zeros((*shape[:-1], shape[-1] + 1)), "shape"),
        (np.zeros((*shape[:-1], shape[-1] - 1)), "shape"),
        (np.zeros((1, *shape)), "shape"),
        (np.float32(0.0), "shape"),
        (good.tolist() + [0.0], "shape"),
    ]


@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_actions_raise_and_leave_env_unchanged(env_id, kwargs):
    env, twin = _make(env_id, **kwargs), _make(env_id, **kwargs)
    env.reset(seed=11)
    twin.reset(seed=11)
    actions = _random_actions(env, 30, seed=12)
    for action in actions[:10]:
        _assert_same_step(env.step(action), twin.step(action))
    for bad, word in _bad_actions(env.action_space):
        state, rng = env.unwrapped.state, _rng_state(env)
        with pytest.raises(ValueError, match=word):
            env.step(bad)
        np.testing.assert_array_equal(env.unwrapped.state, state)
        assert _rng_state(env) == rng
    assert env.unwrapped.elapsed_steps == twin.unwrapped.elapsed_steps
    for action in actions[10:]:
        _assert_same_step(env.step(action), twin.step(action))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_action_message_names_the_problem(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    shape = env.action_space.shape
    with pytest.raises(ValueError, match=r"shape") as excinfo:
        env.step(np.zeros((*shape[:-1], shape[-1] + 1)))
    assert str(shape[-1] + 1) in str(excinfo.value)
    nan = np.zeros(shape)
    nan.flat[0] = np.nan
    with pytest.raises(ValueError, match=r"finite"):
        env.step(nan)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(foo=1), "foo"),
        (dict(mp=-1), "mp"),
        (dict(ms=0.0), "ms"),
        (dict(dt=0), "dt"),
        (dict(dt=-0.02), "dt"),
        (dict(dt=math.nan), "dt"),
        (dict(substeps=0), "substeps"),
        (dict(substeps=-3), "substeps"),
        (dict(substeps=2.5), "substeps"),
        (dict(render_mode="bad"), "render_mode"),
        (dict(render_mode="ansi"), "render_mode"),
    ],
    ids=lambda v: repr(v) if isinstance(v, dict) else None,
)
@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.filterwarnings("ignore:.*render_mode.*")
def test_bad_kwargs_raise(env_id, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_bad_reset_options_raise(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    good = _state()
    nan = good.copy()
    nan[2] = np.nan
    inf = good.copy()
    inf[6] = -np.inf
    bad = {
        "short state": (good[:7], "shape"),
        "long state": (np.append(good, 0.0), "shape"),
        "2-d state": (good[None, :], "shape"),
        "nan state": (nan, "finite"),
        "inf state": (inf, "finite"),
        "stool dropped": (_state(th=2.0), "stool_dropped"),
        "arm too short": (_state(l=0.1), "arm_limit"),
        "leg too high": (_state(y=4.5), "leg_limit"),
        "far away": (_state(x=30.0), "out_of_bounds"),
        "too fast": (_state(xd=31.0), "velocity_limit"),
    }
    for name, (state, match) in bad.items():
        with pytest.raises(ValueError, match=match):
            env.reset(options={"state": state})
        assert name
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"stat": good})
    # Still usable.
    obs, _ = env.reset(options={"state": good})
    np.testing.assert_array_equal(obs, good.astype(np.float32))
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(target_y=0.0), "target_y"),
        (dict(target_y=100.0), "target_y"),
        (dict(target_x=math.inf), "target_x"),
        (dict(param_spread=1.0), "param_spread"),
        (dict(param_spread=-0.1), "param_spread"),
        (dict(push_rate=-1.0), "push_rate"),
        (dict(push_impulse=-1.0), "push_impulse"),
        (dict(observation_noise_std=-0.1), "observation_noise_std"),
        (dict(Ky=-1.0), "Ky"),
        (dict(Qx_max=0.0), "Qx_max"),
    ],
    ids=repr,
)
@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_bad_task_kwargs_raise(env_id, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(env_id, **kwargs)


# --------------------------------------------------------------------------------------------
# reset options, physical actions, info, rewards
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_reset_to_a_given_state(env_id):
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    for _ in range(5):
        s = _state() + rng.uniform(-1, 1, 8) * np.array([5, 0.2, 0.3, 0.5, 2, 2, 2, 3])
        obs, _ = env.reset(seed=int(rng.integers(100)), options={"state": s})
        assert obs.dtype == np.float32
        np.testing.assert_array_equal(obs, s.astype(np.float32))
        np.testing.assert_array_equal(env.unwrapped.state, s)
        assert env.unwrapped.state.dtype == np.float64
    # A list works too, and the env does not keep a reference to the caller's array.
    s = _state(x=1.0)
    obs, _ = env.reset(options={"state": s.tolist()})
    np.testing.assert_array_equal(obs, s.astype(np.float32))
    s[:] = 0.0
    assert env.unwrapped.state[1] > 0.5


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_physical_actions(env_id):
    normalized = gym.make(env_id)
    physical = gym.make(env_id, physical_actions=True)
    q_max = normalized.unwrapped.params.q_max
    assert normalized.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert physical.action_space.dtype == np.float32
    np.testing.assert_array_equal(physical.action_space.high, q_max.astype(np.float32))
    np.testing.assert_array_equal(physical.action_space.low, -q_max.astype(np.float32))
    np.testing.assert_allclose(q_max, [765.18, 394.15, 114.65, 222.07], atol=0.01)

    obs_n, _ = normalized.reset(seed=9)
    obs_p, _ = physical.reset(seed=9)
    np.testing.assert_array_equal(obs_n, obs_p)
    rng = np.random.default_rng(1)
    for _ in range(200):
        a = rng.uniform(-1.5, 1.5, 4)  # some out of range: clipped the same way
        obs_n, rew_n, term_n, trunc_n, info_n = normalized.step(a)
        obs_p, rew_p, term_p, trunc_p, info_p = physical.step(a * q_max)
        np.testing.assert_allclose(physical.unwrapped.state, normalized.unwrapped.state,
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(obs_p, obs_n, rtol=1e-6, atol=1e-6)
        assert rew_p == pytest.approx(rew_n, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(info_p["Q"], np.clip(a, -1, 1) * q_max, rtol=1e-12)
        assert (term_n, trunc_n) == (term_p, trunc_p)
        if term_n or trunc_n:
            break


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_info_and_reward_terms(env_id):
    env = gym.make(env_id)
    base = env.unwrapped
    q_max, d = base.params.q_max, base.params.d
    target = np.array([base.target_x, base.target_y])
    env.reset(seed=21)
    rng = np.random.default_rng(2)
    clipped_any = False
    for k in range(150):
        a = rng.uniform(-2.0, 2.0, 4).astype(np.float32)
        if k % 10 == 0:
            a = np.array([5.0, -7.0, 0.5, -1e6], dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        assert {"reward_tracking", "reward_effort", "seat_error", "seat_position",
                "Q"} <= info.keys()
        clip = np.clip(a.astype(np.float64), -1.0, 1.0)
        clipped_any |= bool(np.any(clip != a))
        np.testing.assert_allclose(info["Q"], clip * q_max, rtol=1e-12, atol=0)
        assert info["Q"].shape == (4,)
        assert reward == info["reward_tracking"] + info["reward_effort"]
        assert info["reward_effort"] == pytest.approx(-0.05 * np.mean(clip**2), rel=1e-12)
        assert info["reward_effort"] <= 0.0
        x, y, l, th = env.unwrapped.state[:4]
        seat = np.array([x - l * math.sin(th), y + d + l * math.cos(th)])
        np.testing.assert_allclose(info["seat_position"], seat, rtol=1e-12, atol=1e-12)
        error = float(np.hypot(*(seat - target)))
        assert info["seat_error"] == pytest.approx(error, rel=1e-12, abs=1e-12)
        assert info["reward_tracking"] == pytest.approx(math.exp(-error / 0.25), rel=1e-12)
        assert 0.0 < info["reward_tracking"] <= 1.0
        assert reward <= 1.0
        if terminated or truncated:
            env.reset()
    assert clipped_any


@pytest.mark.parametrize("target_x", [0.0, -4.0])
@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_start_distribution(env_id, target_x):
    env = gym.make(env_id, target_x=target_x)
    starts = np.array([env.reset(seed=seed)[0] for seed in range(1000)], dtype=np.float64)
    centre = np.array([target_x, 1.112, 1.449, 0, 0, 0, 0, 0])
    half = np.array([8.0, 0.1, 0.1, 0.3, 0.5, 0.5, 0.5, 0.5])
    offset = starts - centre
    assert np.all(np.abs(offset) <= half + 1e-3)
    # Uniform over the whole documented width, centred.
    assert np.all(offset.max(axis=0) > 0.95 * half - 1e-3)
    assert np.all(offset.min(axis=0) < -0.95 * half + 1e-3)
    assert np.all(np.abs(offset.mean(axis=0)) < 0.1 * half)


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_observation_noise(env_id):
    std = 0.01
    env = gym.make(env_id, observation_noise_std=std)
    clean = gym.make(env_id)
    errors = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        clean.reset(seed=seed)
        errors.append(obs - env.unwrapped.state)
        for _ in range(100):
            obs, *_ = env.step(np.zeros(4, dtype=np.float32))
            errors.append(obs - env.unwrapped.state)
    errors = np.array(errors)
    assert abs(errors.std() - std) < 0.1 * std
    assert abs(errors.mean()) < 0.1 * std
    # The noise is on the observation only: the plant evolves as without it.
    env.reset(seed=0)
    clean.reset(seed=0)
    for _ in range(50):
        env.step(np.zeros(4, dtype=np.float32))
        obs_clean, *_ = clean.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_array_equal(env.unwrapped.state, clean.unwrapped.state)
    np.testing.assert_array_equal(obs_clean, clean.unwrapped.state.astype(np.float32))


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_param_spread(env_id):
    spread = 0.2
    env = gym.make(env_id, param_spread=spread)
    nominal = env.unwrapped.params
    names = ("mp", "ms", "d", "g", "y0", "l0", "Ky", "Kl", "Kth", "Cx", "Cy", "Cl", "Cth")
    seen = set()
    for seed in range(20):
        env.reset(seed=seed)
        plant = env.unwrapped.plant
        ratios = np.array([getattr(plant, n) / getattr(nominal, n) for n in names])
        assert np.all(np.abs(ratios - 1.0) <= spread)
        np.testing.assert_array_equal(plant.q_max, nominal.q_max)  # strengths not scaled
        seen.add(ratios.tobytes())
    assert len(seen) == 20
    plain = gym.make(env_id)
    plain.reset(seed=0)
    assert plain.unwrapped.plant == nominal


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_pushes_kick_the_player(env_id):
    env = gym.make(env_id, push_rate=5.0, push_impulse=20.0)
    calm = gym.make(env_id)
    env.reset(seed=1, options={"state": _state()})
    calm.reset(seed=1, options={"state": _state()})
    zero = np.zeros(4, dtype=np.float32)
    kicks = 0
    for _ in range(200):
        before = env.unwrapped.state
        env.step(zero)
        calm.step(zero)
        # A push of 20 N s on ~52 kg changes the running speed by about 0.4 m/s at once.
        if abs(env.unwrapped.state[4] - before[4]) > 0.2:
            kicks += 1
    # 5 pushes a second for 4 s: about 20, Poisson.
    assert 8 <= kicks <= 35, kicks
    assert abs(calm.unwrapped.state[0]) < 1e-6  # no pushes without push_rate


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_soak_random_actions(env_id):
    """200,000 random steps: always finite, always inside the observation space (every
    player random: against a competent partner some observations, a score, never move)."""
    env = gym.make(env_id, **partner_kwargs(env_id, "random"))
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    n_steps = 200_000
    observations = np.empty((n_steps + 1, *env.observation_space.shape), dtype=np.float32)
    rewards = np.empty(n_steps)
    observations[0] = obs
    episodes = 0
    for k in range(1, n_steps + 1):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        rewards[k - 1] = reward
        if terminated or truncated:
            assert env.observation_space.contains(obs)
            episodes += 1
            obs, _ = env.reset()
        observations[k] = obs
    env.close()
    assert episodes >= n_steps // _random_episode_bound(env_id, 500)
    assert np.all(np.isfinite(observations))
    assert np.all(np.isfinite(rewards))
    assert batch_space(env.observation_space, n_steps + 1).contains(observations)
    assert observations.std(axis=0).min() > 0.0


# --------------------------------------------------------------------------------------------
# terminations
# --------------------------------------------------------------------------------------------
TERMINATION_CASES = [
    # (case id, reason, start state, action, extra kwargs)
    ("stool_dropped", "stool_dropped", _state(th=1.5, thd=10.0), [0, 0, 0, 1], {}),
    ("arm_short", "arm_limit", _state(l=0.3, ld=-15.0), [0, 0, -1, 0], {}),
    ("arm_long", "arm_limit", _state(l=2.95, ld=15.0), [0, 0, 1, 0], {}),
    ("leg_low", "leg_limit", _state(y=0.25, yd=-5.0), [0, -1, 0, 0], {}),
    ("leg_high", "leg_limit", _state(y=3.9, yd=10.0), [0, 1, 0, 0], {}),
    ("out_of_bounds", "out_of_bounds", _state(x=19.9, xd=5.0), [1, 0, 0, 0], {}),
    ("out_of_bounds_target", "out_of_bounds", _state(x=-12.0, xd=-5.0), [-1, 0, 0, 0],
     dict(target_x=7.5)),
    ("velocity_fall", "velocity_limit", _state(y=3.9, yd=-29.9), [0, 0, 0, 0], {}),
    ("velocity_spin", "velocity_limit", _state(thd=59.9), [0, 0, 0, 1], {}),
    # A wrist stiffness of 1e300 N m/rad overflows the first RK4 stage: a genuine blow-up.
    ("numerical_blowup", "numerical_blowup", _state(th=0.1, thd=1.0), [0, 0, 0, 0],
     dict(Kth=1e300)),
]


def test_every_termination_reason_has_a_case():
    reasons = {case[1] for case in TERMINATION_CASES}
    assert reasons == set(drubble_module.TERMINATION_REASONS) - {None}


@pytest.mark.parametrize(("reason", "start", "action", "kwargs"),
                         [case[1:] for case in TERMINATION_CASES],
                         ids=[case[0] for case in TERMINATION_CASES])
@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_termination_reasons(env_id, reason, start, action, kwargs):
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=0, options={"state": start})
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, np.float32))
        assert math.isfinite(reward)
        assert np.all(np.isfinite(obs))
        assert env.observation_space.contains(obs)
        if terminated:
            break
        assert "termination" not in info
    else:
        pytest.fail(f"no termination ({reason}) in 100 steps")
    assert not truncated
    assert info["termination"] == reason
    state = env.unwrapped.state
    assert np.all(np.isfinite(state))
    if reason == "numerical_blowup":
        # The last finite state is kept and observed.
        np.testing.assert_array_equal(state, start)
        np.testing.assert_array_equal(obs, start.astype(np.float32))
    else:
        code = drubble_module._termination_of(state, env.unwrapped._batch.cfg[0])
        assert drubble_module.TERMINATION_REASONS[code] == reason


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_terminal_observation_is_clipped_into_the_space(env_id):
    # A state far past the arm limit within one step: observed on the box's edge, not outside.
    env = gym.make(env_id)
    env.reset(options={"state": _state(l=2.999, ld=29.0, thd=59.0)})
    obs, _, terminated, _, info = env.step(np.ones(4, dtype=np.float32))
    assert terminated, info
    assert env.observation_space.contains(obs)


# --------------------------------------------------------------------------------------------
# rendering
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_rgb_array(env_id):
    pytest.importorskip("pygame")
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (450, 800, 3)
    assert frame.dtype == np.uint8
    assert frame.std() > 0  # not a blank image
    for action in _random_actions(env, 25, seed=0, scale=1.0):
        env.step(action)
    moved = env.render()
    assert moved.shape == (450, 800, 3) and moved.dtype == np.uint8
    assert not np.array_equal(frame, moved)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_render_human_under_dummy_driver(env_id):
    pytest.importorskip("pygame")
    assert os.environ["SDL_VIDEODRIVER"] == "dummy"
    env = gym.make(env_id, render_mode="human")
    env.reset(seed=0)
    for action in _random_actions(env, 5, seed=0):
        env.step(action)
    assert env.render() is None
    env.close()
    env.close()  # closing twice is harmless


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_record_video(env_id, tmp_path):
    pytest.importorskip("pygame")
    pytest.importorskip("moviepy")
    env = gym.make(env_id, render_mode="rgb_array", max_episode_steps=30)
    env = gym.wrappers.RecordVideo(env, video_folder=str(tmp_path / "videos"),
                                   episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    steps = 0
    for action in _random_actions(env, 100, seed=0):
        steps += 1
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    assert steps <= 30
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1, list((tmp_path / "videos").iterdir())
    assert videos[0].stat().st_size > 1000


# --------------------------------------------------------------------------------------------
# LQR
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_lqr_holds_the_seat_from_its_equilibrium(env_id):
    from drubble_gym.controllers.lqr import LQRController

    env = gym.make(env_id)
    lqr = LQRController.from_env(env)
    obs, _ = env.reset(seed=0, options={"state": lqr.state_star})
    steps, total = 0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(lqr.act(obs))
        steps += 1
        total += reward
        assert info["seat_error"] < 0.01, (steps, info["seat_error"])
        assert not terminated
        if truncated:
            break
    assert steps == env.unwrapped.task.episode_steps == 500
    assert total > 0.9 * steps


@pytest.mark.parametrize("env_id", STOOL_IDS)
def test_lqr_beats_the_zero_action(env_id):
    from drubble_gym.controllers.lqr import LQRController

    env = gym.make(env_id)
    lqr = LQRController.from_env(env)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)

    def episode_return(policy, seed):
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += reward
            done = terminated or truncated
        return total

    lqr_returns = [episode_return(lqr.act, seed) for seed in range(10)]
    zero_returns = [episode_return(lambda obs: zero, seed) for seed in range(10)]
    assert np.mean(lqr_returns) > np.mean(zero_returns) + 300.0, (lqr_returns, zero_returns)
