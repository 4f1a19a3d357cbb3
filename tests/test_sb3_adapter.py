"""The SB3 adapter over the native vector envs (train/sb3/vec_env.py) against DummyVecEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecNormalize  # noqa: E402

from train.runs.curves import read_monitors  # noqa: E402
from train.sb3.vec_env import GymVectorVecEnv, make_native_vec_env, split_info  # noqa: E402


def _pair(env_id, n, seed, tmp_path, **kwargs):
    ref = make_vec_env(env_id, n_envs=n, seed=seed, env_kwargs=kwargs,
                       monitor_dir=str(tmp_path / "ref" / "monitor"), vec_env_cls=DummyVecEnv)
    ours = make_native_vec_env(env_id, n_envs=n, seed=seed, env_kwargs=kwargs,
                               monitor_dir=tmp_path / "ours" / "monitor", info_keys=None)
    return ref, ours


def _actions(rng, n, scale):
    """Random actions; the even envs also run flat out (out of bounds after ~120 steps)."""
    bias = np.zeros((n, 4))
    bias[::2, 0] = 1.0
    return np.clip(bias + scale * rng.standard_normal((n, 4)), -1, 1).astype(np.float32)


@pytest.mark.parametrize("env_id, kwargs, steps, scale", [
    ("Drubble-v0", {"max_episode_steps": 150}, 400, 0.5),  # truncations and terminations
    ("Drubble-v0", {}, 400, 0.5),
    ("DrubbleJuggle-v0", {"max_episode_steps": 100}, 400, 0.5),
])
def test_adapter_matches_dummy_vec_env(env_id, kwargs, steps, scale, tmp_path):
    n = 5
    ref, ours = _pair(env_id, n, 7, tmp_path, **kwargs)
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(ref.reset(), ours.reset())
    ends = truncations = 0
    for _ in range(steps):
        a = _actions(rng, n, scale)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = ours.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1.dtype == r2.dtype == np.float32
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for a_info, b_info in zip(i1, i2):
            assert a_info["TimeLimit.truncated"] == b_info["TimeLimit.truncated"]
            assert ("terminal_observation" in a_info) == ("terminal_observation" in b_info)
            if "terminal_observation" in a_info:
                np.testing.assert_array_equal(a_info["terminal_observation"],
                                              b_info["terminal_observation"])
                ea, eb = a_info["episode"], b_info["episode"]
                assert ea["l"] == eb["l"]
                assert eb["r"] == pytest.approx(ea["r"], abs=2e-6)
                assert eb["t"] >= 0.0
                ends += 1
                truncations += a_info["TimeLimit.truncated"]
            for key in ("seat_error", "bounces"):
                if key in a_info:
                    assert b_info[key] == pytest.approx(a_info[key])
    assert ends >= n  # the comparison spans several episode ends per env ...
    if kwargs:
        assert 0 < truncations < ends  # ... both kinds
    ref.close()
    ours.close()
    # the learning-curve reader finds the same episodes in the adapter's one monitor CSV
    # as in the per-env Monitor files
    (steps_a, ret_a), (steps_b, ret_b) = read_monitors(tmp_path / "ref"), read_monitors(
        tmp_path / "ours")
    assert len(ret_a) == len(ret_b) == ends
    np.testing.assert_allclose(np.sort(ret_a), np.sort(ret_b), atol=2e-6)
    assert steps_a[-1] == steps_b[-1]


def test_reset_without_new_seed_continues_the_generators(tmp_path):
    ref, ours = _pair("Drubble-v0", 3, 11, tmp_path)
    np.testing.assert_array_equal(ref.reset(), ours.reset())
    # a second reset() without seed() draws the next starts, on both
    np.testing.assert_array_equal(ref.reset(), ours.reset())
    ref.seed(11)
    ours.seed(11)
    first = ours.reset()
    np.testing.assert_array_equal(ref.reset(), first)


def test_vec_env_api_checks_and_vecnormalize():
    venv = VecCheckNan(make_native_vec_env("Drubble-v0", n_envs=4, seed=0), raise_exception=True)
    obs = venv.reset()
    assert obs.shape == (4, 8) and obs.dtype == np.float32
    for _ in range(20):
        venv.step(np.ones((4, 4), dtype=np.float32))
    norm = VecNormalize(make_native_vec_env("Drubble-v0", n_envs=4, seed=0))
    norm.reset()
    for _ in range(50):
        obs, rew, _, _ = norm.step(np.zeros((4, 4), dtype=np.float32))
    assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) <= norm.clip_obs)
    assert norm.obs_rms.count > 50 * 4
    adapter = norm.venv
    assert adapter.get_attr("max_episode_steps") == [500] * 4
    assert adapter.get_attr("render_mode", indices=[1, 2]) == [None, None]
    with pytest.raises(ValueError, match="as a whole"):
        adapter.set_attr("max_episode_steps", 10, indices=[0])
    adapter.set_attr("max_episode_steps", 400)
    assert adapter.venv.max_episode_steps == 400
    assert adapter.env_is_wrapped(gym.Wrapper) == [False] * 4
    norm.close()


def test_env_method_and_render():
    venv = make_native_vec_env("Drubble-v0", n_envs=2, seed=0, render_mode="rgb_array")
    venv.reset()
    with pytest.raises(TypeError, match="not a method"):
        venv.env_method("states")
    assert venv.get_attr("states")[0].shape == (2, 8)
    frames = venv.env_method("render")
    assert len(frames) == 2 and len(frames[0]) == 2 and frames[0][0].ndim == 3
    with pytest.raises(ValueError, match="as a whole"):
        venv.env_method("render", indices=[1])
    h, w, _ = frames[0][0].shape
    tiled = venv.render(mode="rgb_array")  # SB3 tiles the two frames one above the other
    assert tiled.shape == (2 * h, w, 3)
    np.testing.assert_array_equal(tiled[:h], frames[0][0])
    np.testing.assert_array_equal(tiled[h:], frames[0][1])
    venv.close()


def test_bad_arguments():
    with pytest.raises(TypeError, match="VectorEnv"):
        GymVectorVecEnv(gym.make("Drubble-v0"))
    with pytest.raises(ValueError, match="n_envs"):
        make_native_vec_env("Drubble-v0", n_envs=0)
    with pytest.raises(TypeError, match="seed"):
        make_native_vec_env("Drubble-v0", n_envs=2, seed=1.5)


def test_split_info_follows_the_masks():
    info = {"a": np.array([1, 2, 3]), "_a": np.array([True, False, True]),
            "b": np.array([4.0, 5.0, 6.0])}
    assert split_info(info, 3) == [{"a": 1, "b": 4.0}, {"b": 5.0}, {"a": 3, "b": 6.0}]
    assert split_info(info, 3, keys=("b",)) == [{"b": 4.0}, {"b": 5.0}, {"b": 6.0}]


def test_ppo_learns_a_few_hundred_steps_on_the_adapter(tmp_path):
    venv = VecNormalize(make_native_vec_env("Drubble-v0", n_envs=8, seed=0,
                                            monitor_dir=tmp_path))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=512)
    assert model.num_timesteps == 512
    changed = [not np.allclose(b.numpy(), p.detach().numpy())
               for b, p in zip(before, model.policy.parameters())]
    assert any(changed)
    venv.close()
