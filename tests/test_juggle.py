"""Tests of DrubbleJuggle-v0 (drubble_gym.envs.juggle)."""

from __future__ import annotations

import math
import pickle
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401
from drubble_gym import Params
from drubble_gym import ball as bl
from drubble_gym import dynamics as dy
from drubble_gym.envs.juggle import (
    DrubbleJuggleEnv,
    DrubbleJuggleVectorEnv,
    throw_ball,
)

ENV_ID = "DrubbleJuggle-v0"
REST = dy.equilibrium(Params(), x=5.0)
FIXED_THROWS = [(55.0, 11.0), (55.0, 13.0), (70.0, 11.0), (70.0, 13.0), (62.5, 12.0)]


def _chaser(obs: np.ndarray, g: float = 9.81) -> np.ndarray:
    """Run the seat under the ball's predicted landing point (works on (13,) or (N, 13))."""
    obs = np.atleast_2d(obs).astype(np.float64)
    rel_x, rel_y, vx, vy = obs[:, 11], obs[:, 12] - bl.BALL_RADIUS, obs[:, 9], obs[:, 10]
    t = (vy + np.sqrt(np.maximum(vy * vy + 2 * g * rel_y, 0.0))) / g
    land = rel_x + vx * t
    a = np.zeros((obs.shape[0], 4))
    a[:, 0] = np.clip(1.5 * land - 0.4 * obs[:, 4], -1, 1)
    a[:, 3] = np.clip(-3.0 * obs[:, 3] - 0.3 * obs[:, 7] - 0.1 * (vx - 1.0), -1, 1)
    return a.astype(np.float32)


def _rollout(env, seed, steps, policy):
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        obs, r, te, tr, info = env.step(policy(obs))
        trace.append((obs, r, te, tr, info["bounces"], info["impact"], info["score"]))
        if te or tr:
            obs, _ = env.reset()
    return trace


# --------------------------------------------------------------------------------------------
# registration and checkers
# --------------------------------------------------------------------------------------------
def test_registration():
    spec = gym.registry[ENV_ID]
    assert spec.max_episode_steps is None  # the env truncates itself at time_limit
    assert gym.make(ENV_ID).unwrapped.task.episode_steps == 3000
    assert spec.vector_entry_point.endswith("DrubbleJuggleVectorEnv")
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, DrubbleJuggleEnv)
    assert env.observation_space.shape == (13,) and env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    assert env.action_space.shape == (4,)
    assert isinstance(gym.make_vec(ENV_ID, num_envs=2), DrubbleJuggleVectorEnv)


@pytest.mark.parametrize("kwargs", [{}, {"difficulty": "silly", "shaping": True},
                                    {"difficulty": "easy", "ball_mass": 1.0}])
def test_gymnasium_check_env(kwargs):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, render_mode="rgb_array", **kwargs).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


def test_sb3_check_env():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(ENV_ID).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env, warn=True)


# --------------------------------------------------------------------------------------------
# starts, difficulty, truncation
# --------------------------------------------------------------------------------------------
def test_reset_throws_the_ball_from_the_documented_range():
    env = gym.make(ENV_ID)
    for seed in range(30):
        obs, _ = env.reset(seed=seed)
        ball = env.unwrapped.ball
        assert env.observation_space.contains(obs)
        assert ball[0] == 0.0 and ball[1] == bl.BALL_RADIUS
        speed = math.hypot(ball[2], ball[3])
        angle = math.degrees(math.atan2(ball[3], ball[2]))
        assert 11.0 <= speed <= 13.0 and 55.0 <= angle <= 70.0
        assert abs(env.unwrapped.state[0] - 5.0) <= 0.1
        assert obs[0] == pytest.approx(env.unwrapped.state[0] - ball[0])


def test_reset_options_set_the_start_exactly():
    env = gym.make(ENV_ID)
    env.reset(seed=3, options={"throw": (60.0, 12.0), "state": REST})
    np.testing.assert_array_equal(env.unwrapped.ball, throw_ball(60.0, 12.0))
    np.testing.assert_array_equal(env.unwrapped.state, REST)
    ball = (1.0, 4.0, 0.5, -1.0)
    env.reset(options={"ball": ball})
    np.testing.assert_array_equal(env.unwrapped.ball, ball)
    for bad, match in [({"throw": (60.0, 12.0), "ball": ball}, "not both"),
                       ({"throw": (200.0, 12.0)}, "throw"),
                       ({"ball": (0, 1)}, "ball"),
                       ({"ball": (0, 0.1, 0, -1)}, "ball_dropped"),
                       ({"state": np.zeros(8)}, "terminal"),
                       ({"target": 1}, "unknown")]:
        with pytest.raises(ValueError, match=match):
            env.reset(options=bad)


@pytest.mark.parametrize(("difficulty", "half_width", "steps"),
                         [("easy", 0.35, 59), ("hard", 0.30, 50), ("silly", 0.25, 42)])
def test_difficulty_sets_seat_and_pace(difficulty, half_width, steps):
    env = gym.make(ENV_ID, difficulty=difficulty, time_limit=1.0)
    assert env.unwrapped.task.seat_half_width == half_width
    env.reset(seed=0, options={"throw": (70.0, 13.0)})  # airborne for 2.5 s
    k = 0
    truncated = False
    while not truncated and k < 100:
        _, _, terminated, truncated, _ = env.step(np.zeros(4))
        k += 1
        assert not terminated
    assert k == steps  # ceil(1 s / (pace * 0.02 s))
    assert env.unwrapped.game_time == pytest.approx(k * env.unwrapped.task.pace * 0.02)


def test_registered_horizon_is_one_minute_of_game_time():
    assert DrubbleJuggleEnv().task.episode_steps == 3000
    assert DrubbleJuggleEnv(difficulty="easy").task.episode_steps == 3530
    assert DrubbleJuggleEnv(difficulty="silly").task.episode_steps == 2500


# --------------------------------------------------------------------------------------------
# the game: scoring, termination, resting ball
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("throw", FIXED_THROWS)
def test_zero_controller_scores_no_bounces(throw):
    env = gym.make(ENV_ID)
    env.reset(seed=0, options={"throw": throw, "state": REST})
    total = 0.0
    while True:
        _, reward, terminated, truncated, info = env.step(np.zeros(4))
        total += reward
        if terminated or truncated:
            break
    assert terminated and info["termination"] == "ball_dropped"
    assert total == 0.0 and info["bounces"] == 0 and info["score"] == 0


def test_dropped_ball_scores_bounces_until_it_stops_rising():
    env = gym.make(ENV_ID)
    cx, cy = dy.seat_position(REST, Params())
    env.reset(options={"state": REST, "ball": (cx, cy + 2.5, 0.0, 0.0)})
    rewards, impacts, infos = [], 0, []
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(np.zeros(4))
        rewards.append(reward)
        impacts += info["impact"]
        infos.append(info)
        assert not terminated
        if reward:
            assert info["impact"] and info["impulse"] > 0
    total = sum(rewards)
    assert 2 <= total <= 5  # e = 0.8: the rebounds shrink below the 0.5 m rise
    assert impacts > total
    assert info["bounces"] == total
    assert info["max_height"] >= cy + bl.BALL_RADIUS
    assert info["score"] == int(info["distance"] * info["max_height"] * info["bounces"])
    assert all(r in (0.0, 1.0) for r in rewards)


def test_ball_resting_on_a_level_seat_settles_without_scoring():
    env = gym.make(ENV_ID)
    cx, cy = dy.seat_position(REST, Params())
    env.reset(options={"state": REST, "ball": (cx, cy + bl.BALL_RADIUS + 0.01, 0.0, 0.0)})
    total = 0.0
    start = time.perf_counter()
    for _ in range(500):  # 10 s
        obs, reward, terminated, truncated, info = env.step(np.zeros(4))
        total += reward
        assert not terminated
    assert time.perf_counter() - start < 20.0
    assert total <= 1.0
    assert np.all(np.isfinite(env.unwrapped.state)) and np.all(np.isfinite(env.unwrapped.ball))
    gap, _, _ = bl.seat_gap(env.unwrapped.state, env.unwrapped.ball[:2], Params(), 0.30)
    assert abs(gap) < 1e-3  # on the seat, not sunk into it
    assert abs(env.unwrapped.ball[3]) < 0.1


@pytest.mark.parametrize("crouch_steps, period", [(5, 40), (8, 40), (12, 60), (6, 30)])
def test_a_contact_scores_only_after_the_ball_climbed_half_a_metre(crouch_steps, period):
    # Crouching away from a resting ball and letting the springs bring the seat
    # back makes contacts of every kind: hops that climb and chatter that does
    # not. An early rule (ball 0.5 m clear of the seat) let a seat that drops
    # away faster than the ball falls score without the ball climbing at all;
    # PPO found it at once. Each contact must score exactly when the ball rose
    # 0.5 m above the previous contact (per-step sampling: 5 cm of slack).
    env = gym.make(ENV_ID)
    cx, cy = dy.seat_position(REST, Params())
    env.reset(options={"state": REST, "ball": (cx, cy + bl.BALL_RADIUS + 0.01, 0.0, 0.0)})
    crouch = np.array([0.0, -1.0, -1.0, 0.0])
    contact_y, peak = None, -np.inf
    decided = {True: 0, False: 0}
    for step in range(1000):  # 20 s
        obs, reward, terminated, truncated, info = env.step(
            crouch if step % period < crouch_steps else np.zeros(4))
        ball_y = float(obs[8])
        if info["impact"]:
            if contact_y is not None:
                climb = peak - contact_y
                if climb > 0.55:
                    assert reward == 1.0, f"a climb of {climb:.2f} m did not score"
                    decided[True] += 1
                elif climb < 0.45:
                    assert reward == 0.0, f"a climb of {climb:.2f} m scored"
                    decided[False] += 1
            contact_y, peak = ball_y, ball_y
        peak = max(peak, ball_y)
        assert not terminated
    assert decided[False] > 0  # chatter happened and was not paid


def test_chasing_the_ball_scores_and_reports_the_game_score():
    env = gym.make(ENV_ID, difficulty="easy", shaping=True)
    obs, _ = env.reset(seed=0)
    total_bounce = 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(_chaser(obs)[0])
        assert 0.0 <= info["reward_shaping"] <= 0.01
        assert reward == pytest.approx(info["reward_bounce"] + info["reward_shaping"])
        total_bounce += info["reward_bounce"]
        if terminated or truncated:
            break
    assert info["bounces"] == total_bounce >= 1
    assert info["distance"] > 5.0
    assert info["score"] == int(info["distance"] * info["max_height"] * info["bounces"]) > 0


def test_ball_out_of_bounds_terminates():
    env = gym.make(ENV_ID)
    env.reset(options={"state": REST, "ball": (0.0, 39.5, 0.0, 39.0)})
    _, _, terminated, _, info = env.step(np.zeros(4))
    assert terminated and info["termination"] == "ball_out_of_bounds"


# --------------------------------------------------------------------------------------------
# determinism, pickling, bad input, vector env
# --------------------------------------------------------------------------------------------
def _same(a, b):
    for x, y in zip(a, b):
        for u, v in zip(x if isinstance(x, tuple) else (x,), y if isinstance(y, tuple) else (y,)):
            np.testing.assert_array_equal(u, v)


def test_determinism():
    a = _rollout(gym.make(ENV_ID), 5, 300, lambda o: _chaser(o)[0])
    b = _rollout(gym.make(ENV_ID), 5, 300, lambda o: _chaser(o)[0])
    _same(a, b)


def test_pickling_mid_episode():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    obs, _ = env.reset(seed=2)
    for _ in range(50):
        obs, *_ = env.step(_chaser(obs)[0])
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(100):
        r1 = env.step(_chaser(obs)[0])
        r2 = clone.step(_chaser(obs)[0])
        obs = r1[0]
        for u, v in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(u, v)
        if r1[2] or r1[3]:
            break


def test_bad_actions_raise_and_leave_the_env_unchanged():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    state, ball = env.unwrapped.state, env.unwrapped.ball
    for bad in ([0.0, 0.0, 0.0], np.zeros((1, 4)), [0.0, np.nan, 0.0, 0.0],
                [np.inf, 0.0, 0.0, 0.0]):
        with pytest.raises(ValueError):
            env.step(bad)
    np.testing.assert_array_equal(env.unwrapped.state, state)
    np.testing.assert_array_equal(env.unwrapped.ball, ball)
    env.step(np.full(4, 5.0))  # out of range: clipped
    _, _, _, _, info = env.step(np.full(4, -5.0))
    np.testing.assert_allclose(info["Q"], -Params().q_max)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"difficulty": "medium"}, "difficulty"),
    ({"restitution": 1.5}, "restitution"),
    ({"ball_mass": 0.0}, "ball_mass"),
    ({"substeps": 0}, "substeps"),
    ({"target_y": 3.0}, "unknown"),
    ({"shaping": 1}, "shaping"),
])
def test_bad_kwargs_raise(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        DrubbleJuggleEnv(**kwargs)


def test_parameter_overrides_reach_the_plant():
    env = gym.make(ENV_ID, mp=60.0, params=Params(ms=3.0))
    assert env.unwrapped.params.mp == 60.0 and env.unwrapped.params.ms == 3.0
    env.reset(seed=0)
    assert env.unwrapped.state[1] == pytest.approx(
        dy.equilibrium(env.unwrapped.params)[1], abs=0.02)


@pytest.mark.parametrize("max_episode_steps", [40, 3000])
def test_native_vector_env_matches_sync(max_episode_steps):
    n, steps = 3, 300
    native = gym.make_vec(ENV_ID, num_envs=n, max_episode_steps=max_episode_steps)
    sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync",
                        max_episode_steps=max_episode_steps)
    obs_n, _ = native.reset(seed=11)
    obs_s, _ = sync.reset(seed=11)
    np.testing.assert_array_equal(obs_n, obs_s)
    rng = np.random.default_rng(0)
    dones = bounces = 0
    for _ in range(steps):
        actions = _chaser(obs_n) + rng.normal(0.0, 0.2, (n, 4)).astype(np.float32)
        rn = native.step(actions)
        rs = sync.step(actions)
        for u, v in zip(rn[:4], rs[:4]):
            np.testing.assert_array_equal(u, v)
        for key in ("bounces", "score", "impact", "reward_bounce"):
            mask = rs[4].get(f"_{key}", np.zeros(n, dtype=bool))  # absent: all resetting
            np.testing.assert_array_equal(rn[4][f"_{key}"], mask)
            if mask.any():
                np.testing.assert_array_equal(rn[4][key][mask], rs[4][key][mask])
        if rs[2].any():
            np.testing.assert_array_equal(rn[4]["termination"][rs[2]],
                                          rs[4]["termination"][rs[2]])
        obs_n = rn[0]
        dones += int(rn[2].sum() + rn[3].sum())
        bounces += int(rn[1].sum())
    assert dones >= n  # autoresets were exercised
    assert bounces >= 1 or max_episode_steps < 100  # impacts too (short episodes have none)
    native.close()
    sync.close()


def test_vector_env_reset_options_and_mask():
    venv = DrubbleJuggleVectorEnv(num_envs=2)
    venv.reset(seed=0, options={"throw": [(60.0, 12.0), (65.0, 11.0)], "state": REST})
    np.testing.assert_array_equal(venv.balls[1], throw_ball(65.0, 11.0))
    np.testing.assert_array_equal(venv.states[0], REST)
    for _ in range(5):
        venv.step(np.zeros((2, 4)))
    before = venv.balls
    venv.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(venv.balls[1], before[1])
    assert venv.balls[0][0] == 0.0
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[0, 0, 0, 0], [np.nan, 0, 0, 0]]))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(4))


def test_render_rgb_array():
    pytest.importorskip("pygame")
    env = gym.make(ENV_ID, render_mode="rgb_array", difficulty="silly")
    env.reset(seed=0)
    env.step(np.zeros(4))
    frame = env.render()
    assert frame.shape == (450, 800, 3) and frame.dtype == np.uint8
    assert env.unwrapped._renderer.seat_half_width == 0.25
    env.close()
    venv = DrubbleJuggleVectorEnv(num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (450, 800, 3)
    venv.close()
