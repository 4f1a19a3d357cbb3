"""DrubbleVolley-v0: physics at both seats, the net and the walls, the points, the envs."""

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
from drubble_gym.envs import volley
from drubble_gym.envs.volley import (
    NET_HALF_WIDTH,
    NET_TOP_Y,
    WALL_X,
    DrubbleVolleyEnv,
    VolleyTask,
    fixed_contact,
    mirror_state,
    observe_both,
)

ENV_ID = "DrubbleVolley-v0"
FREE = dict(g=0.0, Ky=0.0, Kl=0.0, Kth=0.0, Cx=0.0, Cy=0.0, Cl=0.0, Cth=0.0)
ZERO = np.zeros(4, dtype=np.float32)


def _env(**kwargs) -> DrubbleVolleyEnv:
    kwargs.setdefault("opponent", None)
    return DrubbleVolleyEnv(**kwargs)


def _rest(x: float, params: Params | None = None) -> np.ndarray:
    return dy.equilibrium(params or Params(), x=x)


def test_registration_and_checkers():
    env = gym.make(ENV_ID)
    assert env.observation_space.shape == (24,)
    assert env.action_space.shape == (4,)
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ENV_ID).unwrapped, skip_render_check=True)
        sb3_check_env(gym.make(ENV_ID).unwrapped, warn=True)


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_seat_impact_conserves_momentum_and_reverses_the_normal_speed(side):
    """A ball dropped on either player's level seat, no external forces: the hitter's and
    the ball's momentum is conserved and the seat-normal relative speed reverses times e."""
    free = Params(**FREE)
    env = _env(**FREE, dt=0.004, substeps=1, restitution=0.7)
    s = np.array([side * 10.0, 1.1, 1.45, 0.0, 0.0, 0.0, 0.0, 0.0])
    seat = dy.seat_position(s, free)
    ball = np.array([seat[0], seat[1] + bl.BALL_RADIUS + 0.01, 0.0, -5.0])
    other = np.array([-side * 10.0, 1.1, 1.45, 0.0, 0.0, 0.0, 0.0, 0.0])
    me, partner = (s, other) if side < 0 else (other, s)
    env.reset(seed=0, options={"state": me, "partner_state": partner, "ball": ball})
    hitter = (lambda: env.state) if side < 0 else (lambda: env.partner_state)
    momentum = bl.system_momentum(s, ball[2:], free)
    _, _, _, _, info = env.step_both(ZERO, ZERO)
    assert info["impact"]
    s2, b2 = hitter(), env.ball
    np.testing.assert_allclose(bl.system_momentum(s2, b2[2:], free), momentum, atol=1e-9)
    v_seat = dy.seat_velocity(s2, free)
    assert b2[3] - v_seat[1] == pytest.approx(0.7 * 5.0, rel=1e-3)
    # the other player is untouched (no force on it: it stays at rest)
    still = env.state if side > 0 else env.partner_state
    np.testing.assert_allclose(still[4:], 0.0, atol=1e-12)


def _one_step_ball(ball, **kwargs) -> np.ndarray:
    env = _env(**FREE, dt=0.02, substeps=4, **kwargs)
    env.reset(seed=0, options={"state": _rest(-15.0),
                               "partner_state": _rest(15.0), "ball": ball})
    _, _, _, _, info = env.step_both(ZERO, ZERO)
    assert info["fixed_bounces"] == 1
    return env.ball


@pytest.mark.parametrize("e", [0.8, 0.5])
def test_net_side_and_back_wall_reverse_the_normal_speed_times_e(e):
    # the post's side: normal along x
    b = _one_step_ball([-NET_HALF_WIDTH - bl.BALL_RADIUS - 0.05, 3.0, 5.0, 1.5],
                       wall_restitution=e)
    assert b[2] == pytest.approx(-e * 5.0) and b[3] == pytest.approx(1.5)
    # the back wall
    b = _one_step_ball([WALL_X - bl.BALL_RADIUS - 0.05, 3.0, 4.0, -2.0], wall_restitution=e)
    assert b[2] == pytest.approx(-e * 4.0) and b[3] == pytest.approx(-2.0)
    assert b[0] < WALL_X - bl.BALL_RADIUS


def test_rounded_net_top_reflects_along_its_normal():
    x0, vy = 0.3, -6.0
    yc = NET_TOP_Y + np.sqrt((NET_HALF_WIDTH + bl.BALL_RADIUS) ** 2 - x0 ** 2)
    n = np.array([x0, yc - NET_TOP_Y]) / (NET_HALF_WIDTH + bl.BALL_RADIUS)
    v = np.array([0.0, vy])
    expected = v - (1 + 0.8) * (v @ n) * n
    # 0.1 m above the contact: reached within the step's 0.12 m of flight
    ball = [x0, yc + 0.1, 0.0, vy]
    b = _one_step_ball(ball)
    np.testing.assert_allclose(b[2:], expected, rtol=1e-6)
    assert expected[0] > 0  # sent off to the right, its side of the top
    gap, _ = fixed_contact(b[:2])
    assert gap >= -1e-9


def test_ball_dropped_exactly_on_the_net_top_bounces_straight_up():
    b = _one_step_ball([0.0, NET_TOP_Y + NET_HALF_WIDTH + bl.BALL_RADIUS + 0.05, 0.0, -5.0])
    assert b[2] == 0.0 and b[3] == pytest.approx(0.8 * 5.0)
    assert np.all(np.isfinite(b))


def test_fixed_contact_geometry():
    gap, n = fixed_contact([0.0, 6.0])
    assert gap == pytest.approx(1.0 - 0.7) and np.allclose(n, [0, 1])
    gap, n = fixed_contact([-2.0, 1.0])
    assert gap == pytest.approx(2.0 - 0.7) and np.allclose(n, [-1, 0])
    gap, n = fixed_contact([24.0, 1.0])
    assert gap == pytest.approx(0.8) and np.allclose(n, [-1, 0])
    with pytest.raises(ValueError, match="ball_xy"):
        fixed_contact([np.nan, 1.0])


def test_no_player_crosses_the_net_or_the_wall_under_full_force():
    env = _env(rally_time_limit=1000.0)
    env.reset(seed=0, options={"ball": [-20.0, 30.0, 0.0, 10.0]})
    toward_net = np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32)  # both: own frame
    xs0, xs1 = [], []
    for _ in range(200):
        env.step_both(toward_net, toward_net)
        xs0.append(env.state[0])
        xs1.append(env.partner_state[0])
    assert max(xs0) == -0.5 and min(xs1) == 0.5  # they reached the net and stayed
    env.reset(seed=0, options={"ball": [-20.0, 30.0, 0.0, 10.0], "state": _rest(-20.0),
                               "partner_state": _rest(20.0)})
    for _ in range(200):
        env.step_both(-toward_net, -toward_net)
        xs0.append(env.state[0])
        xs1.append(env.partner_state[0])
    assert min(xs0) == -WALL_X and max(xs1) == WALL_X


def _drop_on(env, x, score=(0, 0), server=0):
    env.reset(seed=0, options={"ball": [x, 0.22, 0.0, -3.0], "score": score, "server": [server]})
    obs, r, term, trunc, info = env.step_both(ZERO, ZERO)
    return r, term, info


def test_points_winner_serves_first_to_five():
    env = _env()
    r, term, info = _drop_on(env, -5.0, server=0)
    assert (r, info["reward_partner"], term) == (-1.0, 1.0, False)
    assert info["point_winner"] == 1 and list(info["score"]) == [0, 1]
    assert info["server"] == 1 and env.ball[0] == pytest.approx(24.0)  # the winner serves
    assert env.ball[2] < 0 and env.state[0] == pytest.approx(-12.5, abs=0.1)  # perturbed
    r, term, info = _drop_on(env, 5.0, score=(4, 3), server=1)
    assert (r, term, info["termination"]) == (1.0, True, "game_over")
    assert list(info["score"]) == [5, 3]


def test_dropping_the_stool_forfeits_the_game():
    env = _env(rally_time_limit=1000.0)
    s = _rest(-10.0)
    s[3], s[7] = 1.4, 20.0  # falling over
    env.reset(seed=0, options={"state": s, "score": (1, 2), "ball": [-20, 30, 0, 10]})
    for _ in range(50):
        _, r, term, _, info = env.step_both(ZERO, ZERO)
        if term:
            break
    assert info["termination"] == "stool_dropped"
    assert r == -(5 - 2) and info["reward_partner"] == 3


def test_mirrored_observations():
    task = VolleyTask()
    rng = np.random.default_rng(3)
    rec = np.zeros(1, task.record_dtype)[0]
    rec["player"] = _rest(-7.0) + rng.normal(0, 0.1, 8)
    rec["partner"] = _rest(4.0) + rng.normal(0, 0.1, 8)
    rec["ball"] = [-3.0, 6.0, 2.0, -1.0]
    rec["score"] = [2, 4]
    mirrored = rec.copy()
    mirrored["player"] = mirror_state(rec["partner"])
    mirrored["partner"] = mirror_state(rec["player"])
    mirrored["ball"] = rec["ball"] * [-1, 1, -1, 1]
    mirrored["score"] = rec["score"][::-1]
    obs0, obs1 = observe_both(task, rec)
    m0, m1 = observe_both(task, mirrored)
    np.testing.assert_array_equal(m1, obs0)
    np.testing.assert_array_equal(m0, obs1)


def test_mirrored_game_plays_the_same():
    """Swapping the players (mirrored) and their actions gives the mirrored game."""
    rng = np.random.default_rng(0)
    s0, s1 = _rest(-8.0), _rest(9.0)
    ball = np.array([-6.0, 4.0, 1.0, 3.0])
    a = _env()
    b = _env()
    a.reset(seed=0, options={"state": s0, "partner_state": s1, "ball": ball})
    b.reset(seed=0, options={"state": mirror_state(s1), "partner_state": mirror_state(s0),
                             "ball": ball * [-1, 1, -1, 1]})
    for _ in range(60):
        u, v = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
        oa, ra, *_ = a.step_both(u, v)
        ob, rb, *_ = b.step_both(v, u)
        np.testing.assert_allclose(ob, a.partner_observation, atol=1e-4)
        np.testing.assert_allclose(b.partner_observation, oa, atol=1e-4)
        assert ra == -rb


def test_determinism_and_pickling():
    def run(env, n=150):
        obs, _ = env.reset(seed=7)
        out = [obs]
        for _ in range(n):
            out.append(env.step(np.full(4, 0.3, np.float32))[0])
        return np.array(out)

    np.testing.assert_array_equal(run(gym.make(ENV_ID)), run(gym.make(ENV_ID)))
    env = gym.make(ENV_ID)
    env.reset(seed=1)
    for _ in range(40):
        env.step(ZERO)
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(40):
        np.testing.assert_array_equal(env.step(ZERO)[0], copy.step(ZERO)[0])


def test_bad_input():
    env = _env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step_both([np.nan, 0, 0, 0], ZERO)
    with pytest.raises(ValueError, match="partner action must be finite"):
        env.step_both(ZERO, [0, np.nan, 0, 0])
    with pytest.raises(ValueError, match="partner action must have shape"):
        env.step_both(ZERO, [0, 0])
    with pytest.raises(ValueError, match="step_both"):
        env.step(ZERO)
    with pytest.raises(ValueError, match="opponent must be one of"):
        gym.make(ENV_ID, opponent="nobody")
    with pytest.raises(TypeError, match="opponent must be"):
        gym.make(ENV_ID, opponent=3)
    with pytest.raises(ValueError, match="server"):
        env.reset(options={"server": 2})
    with pytest.raises(ValueError, match="own half"):
        env.reset(options={"state": _rest(3.0)})
    with pytest.raises(ValueError, match="points_to_win"):
        gym.make(ENV_ID, points_to_win=9)


def test_opponents_by_name_and_object():
    from drubble_gym.controllers import ZeroController
    from drubble_gym.controllers.volley_ai import VolleyAIController

    assert isinstance(gym.make(ENV_ID).unwrapped.partner, VolleyAIController)
    zero = ZeroController()
    assert gym.make(ENV_ID, opponent=zero).unwrapped.partner is zero


def test_computer_player_returns_the_serve_over_the_net():
    env = gym.make(ENV_ID)
    from drubble_gym.controllers.volley_ai import VolleyAIController

    me = VolleyAIController.from_env(env)
    obs, _ = env.reset(seed=0, options={"server": [0]})
    crossed = False
    for _ in range(1500):
        obs, r, term, trunc, info = env.step(me.act(obs))
        crossed |= env.unwrapped.ball[0] > 0.0
        if r != 0.0:
            break
    assert crossed and info["rally_hits"] >= 2


def test_native_vector_env_matches_sync():
    n, steps = 2, 400
    native = gym.make_vec(ENV_ID, num_envs=n, max_episode_steps=150)
    sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", max_episode_steps=150)
    obs_n, _ = native.reset(seed=5)
    obs_s, _ = sync.reset(seed=5)
    np.testing.assert_array_equal(obs_n, obs_s)
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        rn, rs = native.step(actions), sync.step(actions)
        for u, v in zip(rn[:4], rs[:4]):
            np.testing.assert_array_equal(u, v)
        for key in ("score", "rally_hits"):
            mask = rs[4].get(f"_{key}", np.zeros(n, dtype=bool))
            if mask.any():
                np.testing.assert_array_equal(rn[4][key][mask], rs[4][key][mask])
        dones += int(rn[2].sum() + rn[3].sum())
    assert dones >= n


def _play_computer_rally(shaping, seed=0, server=0, level="normal"):
    """Both players the computer (``level``), one point; the per-step rewards and infos."""
    from drubble_gym.controllers.volley_ai import VolleyAIController

    env = gym.make(ENV_ID, points_to_win=1, shaping=shaping,
                   opponent=VolleyAIController(level=level))
    me = VolleyAIController.from_env(env, level=level)
    obs, _ = env.reset(seed=seed, options={"server": [server]})
    rewards, infos = [], []
    while True:
        obs, r, term, trunc, info = env.step(me.act(obs))
        rewards.append(r)
        infos.append(info)
        if term or trunc or info["let"]:
            return np.array(rewards), infos


def test_shaping_is_off_by_default_and_leaves_the_game_unchanged():
    plain, plain_infos = _play_computer_rally(False, seed=1)
    assert all(i["reward_shaping"] == 0.0 for i in plain_infos)
    np.testing.assert_array_equal(plain, [i["reward_point"] for i in plain_infos])
    shaped, infos = _play_computer_rally(1.0, seed=1)
    assert len(shaped) == len(plain)  # the same game: shaping changes the reward only
    for a, b in zip(plain_infos, infos):
        np.testing.assert_array_equal(a["ball"], b["ball"])
        assert a["reward_point"] == b["reward_point"]
        assert a["reward_partner"] == b["reward_partner"]  # the opponent's stays unshaped
    np.testing.assert_allclose(shaped, [i["reward_point"] + i["reward_shaping"] for i in infos])
    doubled, infos2 = _play_computer_rally(2.0, seed=1)
    np.testing.assert_allclose([i["reward_shaping"] for i in infos2],
                               [2.0 * i["reward_shaping"] for i in infos])


def test_shaping_pays_the_touch_and_the_ball_sent_over_once_per_visit():
    _, infos = _play_computer_rally(True, seed=0, server=0, level="hard")  # a long rally
    touch, aim, over = volley.SHAPING_TOUCH, volley.SHAPING_AIM, volley.SHAPING_OVER
    x = np.array([-24.0] + [i["ball"][0] for i in infos])
    shaping = np.array([i["reward_shaping"] for i in infos])
    crossings = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    visits = np.flatnonzero((x[:-1] >= 0) & (x[1:] < 0)) + 1  # steps the ball came back
    first_touches = []
    for start, end in zip(np.r_[0, visits], np.r_[visits, len(infos)]):
        hits = [k for k in range(start, end) if infos[k]["impact"] and x[k + 1] < 0]
        if hits:
            first_touches.append(hits[0])
    assert len(crossings) >= 2 and first_touches, "the computer returns the ball: a rally"
    for k in first_touches:  # the touch, with a part for where the ball is sent
        assert touch <= shaping[k] <= touch + aim
    for k in crossings:  # every crossing here follows player 0's touch
        assert shaping[k] == pytest.approx(over)
    others = np.setdiff1d(np.arange(len(infos)), np.r_[first_touches, crossings])
    assert shaping[others].max() <= 0.01  # juggles and the rest: the dense term at most
    # the computer sends the ball over: the touch that does so earns the whole aim part
    assert any(shaping[k] == pytest.approx(touch + aim) for k in first_touches)


def test_shaping_under_the_ball_on_the_own_half_only():
    env = _env(shaping=True)
    s = _rest(-10.0)
    seat = dy.seat_position(s, Params())
    env.reset(seed=0, options={"state": s, "ball": [seat[0], 9.0, 0.0, 0.0]})
    _, _, _, _, info = env.step_both(ZERO, ZERO)
    assert 0.0095 < info["reward_shaping"] <= 0.01  # right under it
    env.reset(seed=0, options={"state": s, "ball": [seat[0] - 3.0, 9.0, 0.0, 0.0]})
    _, _, _, _, info = env.step_both(ZERO, ZERO)
    assert info["reward_shaping"] == pytest.approx(0.01 * np.exp(-3.0 / 2.5), rel=0.05)
    env.reset(seed=0, options={"state": s, "ball": [8.0, 9.0, 0.0, 0.0]})
    _, _, _, _, info = env.step_both(ZERO, ZERO)
    assert info["reward_shaping"] == 0.0  # coming down on the other half


@pytest.mark.parametrize("bad", [-0.5, float("nan"), float("inf"), "yes", None])
def test_shaping_rejects_a_bad_weight(bad):
    with pytest.raises(ValueError, match="shaping"):
        _env(shaping=bad)


def _serves_after_lets(seed, n_lets=4):
    """Both players' states at every serve after a let (lets after 0.5 s, zero actions)."""
    env = _env(rally_time_limit=0.5)
    env.reset(seed=seed, options={"server": [0]})
    serves = []
    while len(serves) < n_lets:
        _, _, term, trunc, info = env.step_both(ZERO, ZERO)
        assert not (term or trunc)
        if info["let"]:
            serves.append(np.r_[env.state, env.partner_state, env.ball])
    return np.array(serves)


def test_every_serve_after_a_let_or_a_point_is_perturbed_afresh():
    serves = _serves_after_lets(3)
    for i in range(len(serves)):
        for j in range(i):
            assert not np.array_equal(serves[i][:16], serves[j][:16]), "a let replays a rally"
    np.testing.assert_array_equal(serves[:, 16:], np.tile(serves[0, 16:], (len(serves), 1)))
    for s in serves:  # within the reset box around the serve position
        assert abs(s[0] + volley.PLAYER_START_X) <= volley.START_HALF_WIDTHS[0]
        assert abs(s[8] - volley.PLAYER_START_X) <= volley.START_HALF_WIDTHS[0]
    env = _env()
    _, _, info = _drop_on(env, -5.0, server=0)  # after a point: perturbed too
    assert info["point_winner"] == 1 and env.state[0] != -volley.PLAYER_START_X
    assert abs(env.state[0] + volley.PLAYER_START_X) <= volley.START_HALF_WIDTHS[0]


def test_a_game_replays_exactly_from_its_seed_and_other_seeds_differ():
    np.testing.assert_array_equal(_serves_after_lets(3), _serves_after_lets(3))
    assert not np.array_equal(_serves_after_lets(3), _serves_after_lets(4))


def test_the_rallies_of_a_computer_game_differ_and_replay():
    from drubble_gym.controllers.volley_ai import VolleyAIController

    def rallies(seed):
        env = gym.make(ENV_ID, opponent=VolleyAIController(level="hard"), max_episode_steps=3000)
        me = VolleyAIController.from_env(env, level="hard")
        obs, _ = env.reset(seed=seed)
        out, rally = [], []
        while True:
            obs, _, term, trunc, info = env.step(me.act(obs))
            rally.append(info["ball"])
            if info["point_winner"] >= 0 or info["let"] or term or trunc:
                out.append(np.array(rally))
                rally = []
            if term or trunc:
                return out

    first, again = rallies(11), rallies(11)
    assert len(first) >= 3 and len(first) == len(again)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    distinct = {r.tobytes() for r in first}
    assert len(distinct) == len(first), "two rallies of one game are the same"


def test_native_vector_env_matches_single_envs_through_lets():
    n = 2
    native = gym.make_vec(ENV_ID, num_envs=n, opponent=None, rally_time_limit=0.3)
    singles = [_env(rally_time_limit=0.3) for _ in range(n)]
    obs, _ = native.reset(seed=9)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=9 + i)[0])
    zeros = np.zeros((n, 4), np.float32)
    lets = 0
    for _ in range(120):
        obs = native.unwrapped.step_both(zeros, zeros)[0]
        for i, env in enumerate(singles):
            o, _, _, _, info = env.step_both(ZERO, ZERO)
            np.testing.assert_array_equal(obs[i], o)
            lets += bool(info["let"])
    assert lets >= 2 * n
