"""Bad input on the two-player envs and their PettingZoo forms (issue 23): each refused call
raises a clear error and leaves the object exactly as it was; a soak of random, extreme and
invalid input finds no non-finite value, no observation outside its space and no refused
call that changed anything."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym.controllers import ZeroController
from drubble_gym.controllers.volley_ai import VolleyAIController

TWO_PLAYER = [("DrubbleVolley-v0", "opponent"), ("DrubbleDouble-v0", "partner")]
BAD_ACTIONS = [np.full(4, np.nan), np.array([0.0, np.inf, 0.0, 0.0]), np.zeros(3),
               np.zeros((4, 1)), "abcd", None]


def snapshot(obj) -> bytes:
    """Everything ``obj`` holds (records, random streams, counters, controllers), as bytes."""
    return pickle.dumps(obj)


def refused(obj, call, *args, match: str = "", error=ValueError, **kwargs) -> None:
    """``call(*args, **kwargs)`` raises ``error`` matching ``match`` and ``obj`` is unchanged."""
    before = snapshot(obj)
    with pytest.raises(error, match=match):
        call(*args, **kwargs)
    assert snapshot(obj) == before, f"{call.__name__}{args} changed the state it refused"


# ------------------------------------------------------------------ 1: the Volley ball option
@pytest.mark.parametrize("ball, rule", [
    ([0.0, 3.0, 0.0, 0.0], "overlap the net"),  # inside the post
    ([0.3, 4.8, 0.0, 0.0], "overlap the net"),  # inside the rounded top
    ([30.0, 3.0, 0.0, 0.0], "back wall"),  # behind the wall
    ([-26.0, 3.0, 0.0, 0.0], "back wall"),
    ([-10.0, -1.0, 0.0, 0.0], "above the floor"),  # under the floor
    ([-10.0, 0.2, 0.0, -1.0], "above the floor"),  # on it, moving down
    ([-10.0, 41.0, 0.0, 0.0], "at most 40.0 m high"),
    ([-10.0, 3.0, 30.0, 30.0], "m/s fast"),
])
def test_volley_refuses_a_ball_that_decides_the_rally(ball, rule):
    env = gym.make("DrubbleVolley-v0").unwrapped
    env.reset(seed=1)
    refused(env, env.reset, seed=1, options={"ball": ball}, match=rule)
    env.step(np.zeros(4))  # still usable


def test_volley_accepts_a_ball_clear_of_everything():
    env = gym.make("DrubbleVolley-v0").unwrapped
    for ball in ([-10.0, 3.0, 0.0, 0.0], [-24.0, 0.2, 5.0, 8.66], [0.0, 5.7, 0.0, 0.0],
                 [24.8, 3.0, 0.0, 0.0]):
        obs, _ = env.reset(seed=1, options={"ball": ball})
        np.testing.assert_allclose(env.ball, ball)
        np.testing.assert_allclose(obs[8:10], ball[:2], atol=1e-6)


# ------------------------------------------------------------------ 3: step_both
@pytest.mark.parametrize("env_id, keyword", TWO_PLAYER)
def test_step_both_refusal_leaves_the_record_as_it_was(env_id, keyword):
    env = gym.make(env_id, **{keyword: None}).unwrapped
    env.reset(seed=0)
    env.step_both(np.zeros(4), np.zeros(4))
    for bad in BAD_ACTIONS:
        refused(env, env.step_both, bad, [0.5] * 4, match="action")
        refused(env, env.step_both, [0.5] * 4, bad, match="partner action")
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                       **{keyword: None})
    vec.reset(seed=0)
    refused(vec.unwrapped, vec.unwrapped.step_both, np.full((2, 4), np.nan),
            np.full((2, 4), 0.5), match="finite")


@pytest.mark.parametrize("env_id, keyword", TWO_PLAYER)
def test_a_refused_step_does_not_ask_the_partner(env_id, keyword):
    env = gym.make(env_id, **{keyword: "random"}).unwrapped  # the partner draws as it acts
    env.reset(seed=0)
    for bad in BAD_ACTIONS:
        refused(env, env.step, bad, match="action")
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                       **{keyword: "random"})
    vec.reset(seed=0)
    refused(vec.unwrapped, vec.unwrapped.step, np.full((2, 4), np.nan), match="finite")


# ------------------------------------------------------------------ 4: the partner keyword
@pytest.mark.parametrize("env_id, keyword", TWO_PLAYER)
def test_empty_and_class_partners_are_refused(env_id, keyword, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "model.zip").write_bytes(b"not read")  # "" must not mean this folder
    with pytest.raises(ValueError, match="empty name"):
        gym.make(env_id, **{keyword: ""})
    with pytest.raises(ValueError, match="empty name"):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                     **{keyword: " "})
    with pytest.raises(TypeError, match="instance.*VolleyAIController"):
        gym.make(env_id, **{keyword: VolleyAIController})


@pytest.fixture(scope="module")
def drubble_run(tmp_path_factory):
    """A run folder holding an (untrained) PPO model of Drubble-v0 (8 observations)."""
    sb3 = pytest.importorskip("stable_baselines3")
    run = tmp_path_factory.mktemp("drubble_run")
    sb3.PPO("MlpPolicy", gym.make("Drubble-v0"), n_steps=64, device="cpu").save(
        run / "model.zip")
    return run


@pytest.mark.parametrize("env_id, keyword", TWO_PLAYER)
def test_an_opponent_trained_on_another_env_is_refused_at_make(env_id, keyword, drubble_run):
    for spec in (str(drubble_run), drubble_run / "model.zip"):
        with pytest.raises(ValueError, match=rf"trained on another env: its observation space "
                                             rf"is a Box of shape \(8,\), {env_id}'s a Box "
                                             rf"of shape \(2[24],\)"):
            gym.make(env_id, **{keyword: spec})
    from drubble_gym.controllers import PolicyController

    policy = PolicyController.from_run(drubble_run)
    with pytest.raises(ValueError, match="trained on another env"):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                     **{keyword: policy})


def test_an_opponent_trained_on_the_env_is_accepted(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    sb3.PPO("MlpPolicy", gym.make("DrubbleVolley-v0"), n_steps=64, device="cpu").save(
        tmp_path / "model.zip")
    env = gym.make("DrubbleVolley-v0", opponent=str(tmp_path))
    env.reset(seed=0)
    assert np.all(np.isfinite(env.step(np.zeros(4, np.float32))[0]))


# ------------------------------------------------------------------ 2: the AEC form
@pytest.mark.parametrize("module_name", ["volley_v0", "double_v0"])
def test_aec_refuses_a_bad_action_on_its_own_step_and_stays_usable(module_name):
    pytest.importorskip("pettingzoo")
    from drubble_gym import multiagent

    aec = getattr(multiagent, module_name).env()
    aec.reset(seed=0)
    for turn in ("player_0", "player_1"):
        assert aec.agent_selection == turn
        for bad in BAD_ACTIONS:
            refused(aec, aec.step, bad, match=f"action of {turn}")
        aec.step(np.zeros(4, np.float32))
    for _ in range(20):
        obs, _, term, trunc, _ = aec.last()
        assert np.all(np.isfinite(obs))
        aec.step(None if term or trunc else np.zeros(4, np.float32))
        if not aec.agents:
            aec.reset()


@pytest.mark.parametrize("module_name", ["volley_v0", "double_v0"])
def test_parallel_refuses_either_bad_action_naming_the_agent(module_name):
    pytest.importorskip("pettingzoo")
    from drubble_gym import multiagent

    env = getattr(multiagent, module_name).parallel_env()
    env.reset(seed=0)
    zero = np.zeros(4, np.float32)
    for bad in BAD_ACTIONS:
        refused(env, env.step, {"player_0": bad, "player_1": zero}, match="action of player_0")
        refused(env, env.step, {"player_0": zero, "player_1": bad}, match="action of player_1")


# ------------------------------------------------------------------ 10: max_cycles
@pytest.mark.parametrize("module_name", ["volley_v0", "double_v0"])
def test_max_cycles_is_the_episode_length_in_steps(module_name):
    pytest.importorskip("pettingzoo")
    from drubble_gym import multiagent

    module = getattr(multiagent, module_name)
    for kwargs in ({}, {"difficulty": "easy"}, {"dt": 0.01}):
        env = module.parallel_env(max_cycles=7, **kwargs)
        assert env.env.task.episode_steps == 7
    for bad in (0, -3, 2.5, True, "7"):
        with pytest.raises(ValueError, match="max_cycles must be a positive integer"):
            module.parallel_env(max_cycles=bad)
    with pytest.raises(ValueError, match="max_cycles .* or time_limit .*not both"):
        module.env(max_cycles=5, time_limit=3.0)


# ------------------------------------------------------------------ the soak
class Tally:
    """What the soak counts: each must stay zero."""

    def __init__(self) -> None:
        self.non_finite = 0
        self.outside_space = 0
        self.refusal_changed_state = 0
        self.refused = 0
        self.steps = 0

    def observe(self, space: gym.spaces.Box, obs, *numbers) -> None:
        obs = np.asarray(obs)
        values = [obs, *(np.asarray(v, dtype=float) for v in numbers)]
        self.non_finite += sum(int(np.sum(~np.isfinite(v))) for v in values)
        self.outside_space += int(not space.contains(obs))

    def info(self, info: dict) -> None:
        for value in info.values():
            if isinstance(value, (float, np.ndarray)) and np.asarray(value).dtype.kind == "f":
                self.non_finite += int(np.sum(~np.isfinite(value)))

    def try_refused(self, obj, call, *args, **kwargs) -> None:
        before = snapshot(obj)
        try:
            call(*args, **kwargs)
        except ValueError:
            self.refused += 1
            self.refusal_changed_state += snapshot(obj) != before
        else:
            raise AssertionError(f"{call.__name__}{args!r} was accepted")

    def assert_clean(self, what: str) -> None:
        assert (self.non_finite, self.outside_space, self.refusal_changed_state) == (0, 0, 0), (
            f"{what}: {self.non_finite} non-finite values, {self.outside_space} observations "
            f"outside the space, {self.refusal_changed_state} refusals that changed state "
            f"(in {self.steps} steps, {self.refused} refusals)")
        assert self.steps > 100 and self.refused > 50, (self.steps, self.refused)


EXTREMES = [np.full(4, 1e6), np.full(4, -1e6), np.array([1.0, -1.0, 1.0, -1.0]),
            np.full(4, np.finfo(np.float32).max), np.full(4, 1e-300)]
BAD_OPTIONS = [{"state": [np.nan] * 8}, {"ball": [0.0, 3.0, 0.0, 0.0]},
               {"partner_state": [1.0] * 7}, {"nonsense": 1}]


def soak_actions(rng: np.random.Generator, space: gym.spaces.Box, n: int):
    """``n`` actions: mostly random, one in five extreme, one in four invalid (True)."""
    for _ in range(n):
        u = rng.random()
        if u < 0.25:
            yield BAD_ACTIONS[rng.integers(len(BAD_ACTIONS))], True
        elif u < 0.45:
            yield EXTREMES[rng.integers(len(EXTREMES))].astype(np.float32), False
        else:
            yield space.sample(), False


def soak_reset(env, tally: Tally, rng: np.random.Generator, seed: int):
    options = BAD_OPTIONS[rng.integers(len(BAD_OPTIONS))]
    if options.get("ball") is not None and env.unwrapped.task.env_id != "DrubbleVolley-v0":
        options = {"state": [np.inf] * 8}
    tally.try_refused(env, env.reset, seed=seed, options=options)
    return env.reset(seed=seed)


@pytest.mark.parametrize("env_id, keyword", TWO_PLAYER)
@pytest.mark.parametrize("partner", ["game_ai", None])
def test_soak_of_the_two_player_envs(env_id, keyword, partner):
    env = gym.make(env_id, **{keyword: partner}, time_limit=4.0).unwrapped
    rng = np.random.default_rng(23)
    env.action_space.seed(23)
    tally = Tally()
    obs, _ = soak_reset(env, tally, rng, 0)
    step = env.step if partner is not None else (
        lambda a: env.step_both(a, env.action_space.sample()))
    for k, (action, bad) in enumerate(soak_actions(rng, env.action_space, 600)):
        if bad:
            if partner is not None:
                tally.try_refused(env, env.step, action)
            elif k % 2:  # the partner's action is the bad one
                tally.try_refused(env, env.step_both, env.action_space.sample(), action)
            else:
                tally.try_refused(env, env.step_both, action, np.zeros(4))
            continue
        obs, reward, terminated, truncated, info = step(action)
        tally.steps += 1
        tally.observe(env.observation_space, obs, reward)
        tally.observe(env.observation_space, env.partner_observation)
        tally.info(info)
        if terminated or truncated:
            obs, _ = soak_reset(env, tally, rng, k)
            tally.observe(env.observation_space, obs)
    tally.assert_clean(f"{env_id} with {keyword}={partner}")


@pytest.mark.parametrize("module_name", ["volley_v0", "double_v0"])
def test_soak_of_the_pettingzoo_forms(module_name):
    pytest.importorskip("pettingzoo")
    from drubble_gym import multiagent

    module = getattr(multiagent, module_name)
    rng = np.random.default_rng(23)
    par, aec = module.parallel_env(max_cycles=150), module.env(max_cycles=150)
    space = par.action_space("player_0")
    space.seed(23)
    tally = Tally()
    par.reset(seed=0)
    aec.reset(seed=0)
    actions = soak_actions(rng, space, 1200)
    for k, (action, bad) in enumerate(actions):
        if k % 2 == 0:
            soak_parallel_step(par, tally, rng, action, bad, space)
        else:
            soak_aec_step(aec, tally, action, bad, space)
    tally.assert_clean(module_name)


def soak_parallel_step(par, tally: Tally, rng, action, bad: bool, space) -> None:
    other = space.sample()
    if bad:
        pair = [action, other] if rng.random() < 0.5 else [other, action]
        tally.try_refused(par, par.step, dict(zip(("player_0", "player_1"), pair)))
        return
    obs, rewards, terms, truncs, infos = par.step({"player_0": action, "player_1": other})
    tally.steps += 1
    for agent in ("player_0", "player_1"):
        tally.observe(par.observation_space(agent), obs[agent], rewards[agent])
        tally.info(infos[agent])
    if not par.agents:
        par.reset(seed=int(rng.integers(1000)))


def soak_aec_step(aec, tally: Tally, action, bad: bool, space) -> None:
    if not aec.agents:
        aec.reset(seed=tally.steps)
        return
    agent = aec.agent_selection
    obs, reward, term, trunc, info = aec.last()
    tally.observe(aec.observation_space(agent), obs, reward)
    tally.info(info)
    if term or trunc:
        aec.step(None)
    elif bad:
        tally.try_refused(aec, aec.step, action)
    else:
        aec.step(action)
        tally.steps += 1


def test_a_zero_opponent_snapshot_is_stable():
    """The soak's premise: two snapshots of an untouched env are the same bytes."""
    env = gym.make("DrubbleVolley-v0", opponent=ZeroController()).unwrapped
    env.reset(seed=0)
    assert snapshot(env) == snapshot(env)
