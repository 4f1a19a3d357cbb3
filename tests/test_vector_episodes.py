"""The benchmark runner's batched episodes (run_vector_episodes) and the training's
evaluations that run on them (FixedSeedEval, first_episode_returns)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym.benchmark.runner import ControllerError, run_episode, run_vector_episodes
from drubble_gym.controllers import LQRController


class _Constant:
    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)

    def reset(self):
        pass

    def act(self, obs):
        return self.action


def _controllers(env):
    # LQR (a long episode), full force and half force the other way (shorter, different)
    return [LQRController.from_env(env), _Constant([1.0] * 4), _Constant([-0.5] * 4)]


def test_each_env_gives_run_episodes_return_on_its_seed():
    single = gym.make("Drubble-v0")
    controllers = _controllers(single)
    vector = gym.make_vec("Drubble-v0", num_envs=3)
    seeds = [7, 3, 11]
    got = run_vector_episodes(
        vector, lambda obs: np.stack([c.act(o) for c, o in zip(controllers, obs)]), seeds)
    expected = [run_episode(single, c, seed=s) for c, s in zip(controllers, seeds)]
    assert got["returns"].tolist() == [ep["return"] for ep in expected]
    assert got["lengths"].tolist() == [ep["length"] for ep in expected]
    assert got["terminated"].tolist() == [ep["terminated"] for ep in expected]
    assert got["truncated"].tolist() == [ep["truncated"] for ep in expected]
    assert len(set(got["lengths"].tolist())) == 3  # the episodes ended at different steps


def test_a_bad_batch_names_the_controller_and_the_env():
    vector = gym.make_vec("Drubble-v0", num_envs=2)
    with pytest.raises(ControllerError, match=r"'mine'.*shape \(2, 3\)"):
        run_vector_episodes(vector, lambda obs: np.zeros((2, 3)), [0, 1], name="mine")
    nan = np.zeros((2, 4))
    nan[1, 2] = np.nan
    with pytest.raises(ControllerError, match=r"seed 5\) at step 0.*non-finite.*env 1"):
        run_vector_episodes(vector, lambda obs: nan, [4, 5])
    with pytest.raises(ValueError, match="3 seeds for a vector env of 2"):
        run_vector_episodes(vector, lambda obs: np.zeros((2, 4)), [0, 1, 2])


def _residual(venv, scale):
    from train.sb3.residual import ResidualLQRVecEnvWrapper

    return venv if scale is None else ResidualLQRVecEnvWrapper(venv, scale)


def _model_and_envs(n_eval, scale=None):
    """A small PPO on a normalized native training env whose statistics have moved, and a
    frozen normalized native eval env of ``n_eval`` envs from seed 1000 on; with a
    ``scale`` both envs residual (``VecNormalize`` over the residual wrapper of that scale
    over the native adapter, as ``python -m train --residual lqr`` builds them)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3 import envs

    cfg = {"vec_env": "native", "n_eval_episodes": n_eval, "eval_seed_start": 1000}
    train = VecNormalize(_residual(envs.build_vec_env("Drubble-v0", cfg, 4, 0, None, False),
                                   scale))
    model = PPO("MlpPolicy", train, seed=3, device="cpu", n_steps=64, batch_size=64,
                policy_kwargs={"net_arch": [8], "log_std_init": 0.0})
    with torch.no_grad():
        model.policy.action_net.bias.data[:] = 0.6  # strong pushes: episodes of many lengths
    train.reset()
    rng = np.random.default_rng(0)
    for _ in range(30):
        train.step(rng.uniform(-1, 1, (4, 4)).astype(np.float32))
    frozen = VecNormalize(_residual(envs.build_eval_env("Drubble-v0", cfg), scale),
                          training=False, norm_reward=False)
    return model, frozen


def _callback(model, eval_env, out, counted, n_eval_episodes=None, first_seed=1000):
    from stable_baselines3.common.callbacks import BaseCallback

    from train.sb3.callbacks import FixedSeedEval

    class Count(BaseCallback):
        def _on_step(self):
            counted.append(self.model.num_timesteps)
            return True

    cb = FixedSeedEval(eval_env, first_seed=first_seed,
                       n_eval_episodes=n_eval_episodes or eval_env.num_envs,
                       eval_freq=1, log_path=str(out / "eval"), best_model_save_path=str(out),
                       deterministic=True, callback_on_new_best=Count(), verbose=0)
    cb.init_callback(model)
    return cb


def _spy_on_run_vector_episodes(monkeypatch):
    """The vector envs ``run_vector_episodes`` is called on, from now on."""
    from drubble_gym.benchmark import runner

    seen = []
    real = runner.run_vector_episodes

    def spy(env, *args, **kwargs):
        seen.append(env)
        return real(env, *args, **kwargs)

    monkeypatch.setattr(runner, "run_vector_episodes", spy)
    return seen


def _one_env_eval(native_eval, scale):
    """The one-env ``DummyVecEnv`` of the same evaluation seeds as ``native_eval``
    (``build_eval_env`` without the native vector env; residual of ``scale`` when given),
    under a frozen ``VecNormalize`` like it."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from train.profiles.envs import FixedSeedsWrapper
    from train.sb3.residual import ResidualLQRWrapper

    def make():
        env = gym.make("Drubble-v0")
        if scale is not None:
            env = ResidualLQRWrapper(env, scale)
        return Monitor(FixedSeedsWrapper(env, range(1000, 1000 + native_eval.num_envs)))

    return VecNormalize(DummyVecEnv([make]), training=False, norm_reward=False)


def _refuse_evaluate_policy(monkeypatch):
    from stable_baselines3.common import callbacks as sb3_callbacks

    def refuse(*args, **kwargs):
        raise AssertionError("evaluate_policy called")

    monkeypatch.setattr(sb3_callbacks, "evaluate_policy", refuse)


# residual scale 2: the policy's strong pushes overcome LQR, episodes of many lengths
@pytest.mark.parametrize("scale", [None, 2.0], ids=["plain", "residual"])
def test_fixed_seed_eval_runs_the_runners_loops_with_evaluate_policys_records(tmp_path,
                                                                            monkeypatch,
                                                                            scale):
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import sync_envs_normalization

    from train.sb3.residual import ResidualLQRVectorWrapper

    model, native_eval = _model_and_envs(5, scale)
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    one_env = _one_env_eval(native_eval, scale)
    # a residual run without the native env has residual gym envs under its DummyVecEnv;
    # here the training env is native, so the statistics are copied VecNormalize to
    # VecNormalize (what sync_envs_normalization does when the wrappers match)
    from train.sb3 import callbacks

    def sync(train_env, eval_env):
        if eval_env is one_env:
            one_env.obs_rms = train_env.obs_rms.copy()
        else:
            sync_envs_normalization(train_env, eval_env)

    monkeypatch.setattr(callbacks, "sync_envs_normalization", sync)
    sync(model.get_env(), one_env)
    one_env.env_method("restart")
    expected, expected_lengths = evaluate_policy(model, one_env, n_eval_episodes=5,
                                                 deterministic=True, return_episode_rewards=True)
    _refuse_evaluate_policy(monkeypatch)
    seen = _spy_on_run_vector_episodes(monkeypatch)
    runs = {}
    for kind, eval_env in (("one env", one_env), ("native", native_eval)):
        out = tmp_path / kind
        counted: list[int] = []
        cb = _callback(model, eval_env, out, counted, n_eval_episodes=5,
                       first_seed=1000 if kind == "native" else None)
        for _ in range(2):  # the second evaluation: no new best
            assert cb.on_step()
        data = np.load(out / "eval" / "evaluations.npz")
        runs[kind] = ({k: data[k] for k in data.files}, counted, cb.last_mean_reward)
        assert (out / "best_model.zip").is_file()
    assert len(seen) == 2  # the native evaluations; the one-env ones ran run_episode
    assert all(isinstance(e, ResidualLQRVectorWrapper) == (scale is not None) for e in seen)
    # the residual wrapper's own LQR and scale: the applied actions of training
    assert all(e.scale == scale and e.lqr is native_eval.venv.lqr
               for e in seen if scale is not None)
    (one, one_best, one_mean), (new, new_best, new_mean) = runs.values()
    assert sorted(new) == sorted(one) and new_best == one_best == [0]
    assert np.array_equal(new["timesteps"], one["timesteps"])
    assert len(set(expected_lengths)) > 1  # episodes of different lengths
    # the one-env evaluation plays the seeds one after the other, as evaluate_policy on it
    assert one["ep_lengths"][0].tolist() == list(expected_lengths)
    np.testing.assert_allclose(one["results"][1], expected, rtol=0, atol=1e-5)
    # the batched one lists the episodes in the order they ended
    assert new["ep_lengths"][0].tolist() == sorted(expected_lengths)
    np.testing.assert_allclose(sorted(new["results"][1]), sorted(expected), rtol=0, atol=1e-5)
    assert new_mean == pytest.approx(one_mean, abs=1e-5)
    assert one_mean == pytest.approx(np.mean(expected), abs=1e-5)


def test_the_one_env_evaluation_needs_a_one_env_dummy_vec_env():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.sb3.callbacks import single_env_episodes

    two = DummyVecEnv([lambda: gym.make("Drubble-v0")] * 2)
    model = PPO("MlpPolicy", two, device="cpu", n_steps=64, batch_size=64)
    with pytest.raises(TypeError, match="DummyVecEnv of 2 envs.*needs a DummyVecEnv of one env"):
        single_env_episodes(model, two, 1)


@pytest.mark.parametrize("scale", [None, 2.0], ids=["plain", "residual"])
def test_first_episode_returns_on_a_normalized_native_env_match_the_sb3_loop(monkeypatch,
                                                                              scale):
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3 import callbacks, envs
    from train.sb3.residual import ResidualLQRVectorWrapper

    model, _ = _model_and_envs(2, scale)
    bench = VecNormalize(_residual(envs.build_benchmark_env(
        "Drubble-v0", {"benchmark_eval_episodes": 4, "vec_env": "native"}), scale),
        training=False, norm_reward=False)
    bench.obs_rms = model.get_vec_normalize_env().obs_rms.copy()
    bench.seed(0)  # the loop first_episode_returns had, on the SB3 VecEnv
    obs = bench.reset()
    expected, running = np.zeros(4), np.ones(4, dtype=bool)
    while running.any():
        actions, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, _ = bench.step(actions)
        expected[running] += rewards[running]
        running &= ~dones
    seen = _spy_on_run_vector_episodes(monkeypatch)
    got = callbacks.first_episode_returns(model, bench)
    assert len(seen) == 1 and isinstance(seen[0], ResidualLQRVectorWrapper) == (scale is not None)
    assert got == pytest.approx(expected, abs=1e-5)
    assert len(set(np.round(got, 3).tolist())) == 4
