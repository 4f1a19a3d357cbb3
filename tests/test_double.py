"""DrubbleDouble-v0: turns, both seats, the shared score, the envs."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import drubble_gym  # noqa: F401
from drubble_gym import Params
from drubble_gym import ball as bl
from drubble_gym import dynamics as dy
from drubble_gym.envs.double import DrubbleDoubleEnv

ENV_ID = "DrubbleDouble-v0"
FREE = dict(g=0.0, Ky=0.0, Kl=0.0, Kth=0.0, Cx=0.0, Cy=0.0, Cl=0.0, Cth=0.0)
ZERO = np.zeros(4, dtype=np.float32)


def test_checkers():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)
        sb3_check_env(gym.make(ENV_ID).unwrapped, warn=True)


@pytest.mark.parametrize("active", [0, 1])
def test_only_the_active_seat_collides_and_the_turn_passes(active):
    free = Params(**FREE)
    env = DrubbleDoubleEnv(partner=None, **FREE, dt=0.004, substeps=1)
    s0 = np.array([0.0, 1.1, 1.45, 0.0, 0.0, 0.0, 0.0, 0.0])
    s1 = s0.copy()  # both under the same ball: only the active one's seat touches it
    seat = dy.seat_position(s0, free)
    ball = np.array([seat[0], seat[1] + bl.BALL_RADIUS + 0.01, 0.0, -5.0])
    env.reset(seed=0, options={"state": s0, "partner_state": s1, "ball": ball,
                               "active": [active]})
    momentum = bl.system_momentum(s0, ball[2:], free)
    _, r, _, _, info = env.step_both(ZERO, ZERO)
    assert info["impact"] and info["active"] == 1 - active
    assert r == 1.0 and info["reward_partner"] == 1.0
    hit, other = (env.state, env.partner_state) if active == 0 else (env.partner_state,
                                                                     env.state)
    np.testing.assert_allclose(bl.system_momentum(hit, env.ball[2:], free), momentum, atol=1e-9)
    np.testing.assert_allclose(other[4:], 0.0, atol=1e-12)  # the other seat was not touched


def test_computer_pair_keeps_the_ball_up():
    env = gym.make(ENV_ID)
    from drubble_gym.controllers.volley_ai import DoubleAIController

    me = DoubleAIController.from_env(env)
    obs, _ = env.reset(seed=0)
    for _ in range(1000):
        obs, r, term, trunc, info = env.step(me.act(obs))
        assert not term
    assert info["bounces"] >= 5 and info["score"] > 0


def test_dropped_ball_ends_the_game_and_bad_input():
    env = DrubbleDoubleEnv(partner=None)
    env.reset(seed=0, options={"ball": [20.0, 0.22, 0.0, -3.0]})
    _, _, term, _, info = env.step_both(ZERO, ZERO)
    assert term and info["termination"] == "ball_dropped"
    with pytest.raises(ValueError, match="partner action must be finite"):
        env.step_both(ZERO, [np.inf, 0, 0, 0])
    with pytest.raises(ValueError, match="active"):
        env.reset(options={"active": [3]})


def test_determinism_pickling_and_vector_equivalence():
    a, b = gym.make(ENV_ID), gym.make(ENV_ID)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    np.testing.assert_array_equal(oa, ob)
    for _ in range(30):
        np.testing.assert_array_equal(a.step(ZERO)[0], b.step(ZERO)[0])
    c = pickle.loads(pickle.dumps(a))
    for _ in range(30):
        np.testing.assert_array_equal(a.step(ZERO)[0], c.step(ZERO)[0])
    n = 2
    native = gym.make_vec(ENV_ID, num_envs=n, max_episode_steps=100)
    sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", max_episode_steps=100)
    np.testing.assert_array_equal(native.reset(seed=1)[0], sync.reset(seed=1)[0])
    rng = np.random.default_rng(1)
    dones = 0
    for _ in range(250):
        actions = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        rn, rs = native.step(actions), sync.step(actions)
        for u, v in zip(rn[:4], rs[:4]):
            np.testing.assert_array_equal(u, v)
        dones += int(rn[2].sum() + rn[3].sum())
    assert dones >= n


def test_shaping_on_player_0s_turn_only_and_off_by_default():
    s0 = dy.equilibrium(Params(), x=5.0)
    s1 = dy.equilibrium(Params(), x=10.0)
    seat = dy.seat_position(s0, Params())
    ball = [seat[0], 9.0, 0.0, 0.0]
    shaped = DrubbleDoubleEnv(partner=None, shaping=True)
    plain = DrubbleDoubleEnv(partner=None)
    for active, paid in ((0, True), (1, False)):
        options = {"state": s0, "partner_state": s1, "ball": ball, "active": [active]}
        shaped.reset(seed=0, options=options)
        plain.reset(seed=0, options=options)
        _, r, _, _, info = shaped.step_both(ZERO, ZERO)
        _, r_plain, _, _, info_plain = plain.step_both(ZERO, ZERO)
        assert info_plain["reward_shaping"] == 0.0 and r_plain == 0.0
        assert r == info["reward_shaping"] and info["reward_partner"] == 0.0
        if paid:
            assert 0.0095 < r <= 0.01
        else:
            assert r == 0.0
    with pytest.raises(TypeError, match="shaping"):
        DrubbleDoubleEnv(partner=None, shaping="yes")


def test_every_game_is_a_new_throw_and_replays_from_its_seed():
    """Double has one throw per game (a drop ends it; there is no serve to draw again
    within a game): each reset without a seed draws a new throw and start from the env's
    generator, and a game replays exactly from its seed."""
    from drubble_gym.controllers.volley_ai import DoubleAIController

    def game(env, seed=None):
        me = DoubleAIController.from_env(env)
        obs, _ = env.reset(seed=seed)
        balls = [env.unwrapped.ball]
        while True:
            obs, _, term, trunc, info = env.step(me.act(obs))
            balls.append(info["ball"])
            if term or trunc:
                return np.array(balls)

    env = gym.make(ENV_ID, max_episode_steps=1500)
    first = game(env, seed=21)
    later = [game(env) for _ in range(3)]
    starts = {g[0].tobytes() for g in [first, *later]}
    assert len(starts) == 4, "two games started with the same throw"
    np.testing.assert_array_equal(game(gym.make(ENV_ID, max_episode_steps=1500), seed=21), first)
