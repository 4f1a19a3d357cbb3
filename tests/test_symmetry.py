"""Drubble-v0's mirror symmetry, and the mirror-symmetric policy that uses it."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

import drubble_gym  # noqa: F401 - registers the envs
from train import cli  # noqa: E402
from train.sb3.symmetry import MirrorSymmetricPolicy

QUIET = ["--no-progress", "--no-tensorboard", "--video-steps", "0", "--final-eval-seeds", "2"]
TINY = ["n_steps=64", "batch_size=64", "n_epochs=1", "vec_env=native", "eval_freq=128",
        "checkpoint_freq=128", "n_eval_episodes=2", "benchmark_eval_episodes=0",
        "policy_kwargs={net_arch: [8, 8]}"]


def _mirror(env):
    m = env.unwrapped.task.mirror_symmetry()
    return m.observation_signs, m.observation_centre, m.action_signs


def test_the_declared_mirror_flips_position_tilt_run_force_and_wrist():
    env = gym.make("Drubble-v0", target_x=2.0)
    obs_signs, centre, act_signs = _mirror(env)
    assert obs_signs.tolist() == [-1, 1, 1, -1, -1, 1, 1, -1]
    assert act_signs.tolist() == [-1, 1, 1, -1]
    assert centre.tolist() == [2.0, 0, 0, 0, 0, 0, 0, 0]
    assert gym.make("DrubbleJuggle-v0").unwrapped.task.mirror_symmetry() is None


@pytest.mark.parametrize("target_x", [0.0, 2.0])
def test_a_mirrored_start_under_mirrored_actions_is_the_mirrored_trajectory(target_x):
    env = gym.make("Drubble-v0", target_x=target_x)
    obs_signs, centre, act_signs = _mirror(env)
    mirror = (1.0 - obs_signs) * centre
    rng = np.random.default_rng(1)
    for seed in range(5):
        start, _ = env.reset(seed=seed)
        actions = rng.uniform(-1.0, 1.0, (60, 4))
        env.reset(options={"state": start})
        there = [env.step(a)[:2] for a in actions]
        env.reset(options={"state": obs_signs * start + mirror})
        back = [env.step(act_signs * a)[:2] for a in actions]
        for (obs, reward), (obs_m, reward_m) in zip(there, back):
            # float32 observations: the mirror about x = 2 rounds differently
            np.testing.assert_allclose(obs_signs * obs + mirror, obs_m, rtol=0, atol=1e-5)
            assert reward == pytest.approx(reward_m, abs=1e-12)
    # not trivially true: the mirrored start under the unmirrored action goes elsewhere
    env.reset(options={"state": obs_signs * start + mirror})
    assert not np.allclose(env.step(actions[0])[0], back[0][0])


def _policy(**extra):
    obs_space = spaces.Box(-np.inf, np.inf, (8,), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
    kwargs = dict(observation_signs=[-1, 1, 1, -1, -1, 1, 1, -1],
                  observation_centre=[0.5, 0, 0, 0, 0, 0, 0, 0], action_signs=[-1, 1, 1, -1],
                  net_arch=[16, 16])
    kwargs.update(extra)
    return MirrorSymmetricPolicy(obs_space, act_space, lambda _: 1e-3, **kwargs)


def test_the_policy_gives_mirrored_observations_mirrored_actions_and_equal_values():
    th.manual_seed(0)
    policy = _policy()
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=8), rng.uniform(0.5, 2.0, 8)
    policy.set_normalization(mean, std)
    raw = rng.normal(size=(32, 8))
    signs, act_signs = np.array([-1, 1, 1, -1, -1, 1, 1, -1.]), np.array([-1, 1, 1, -1.])
    mirrored_raw = signs * raw + (1 - signs) * np.array([0.5, 0, 0, 0, 0, 0, 0, 0])

    def normalized(o):
        return th.as_tensor((o - mean) / std, dtype=th.float32)

    with th.no_grad():
        a = policy.get_distribution(normalized(raw)).mode().numpy()
        a_m = policy.get_distribution(normalized(mirrored_raw)).mode().numpy()
        v = policy.predict_values(normalized(raw)).numpy()
        v_m = policy.predict_values(normalized(mirrored_raw)).numpy()
        actions = th.as_tensor(rng.uniform(-1, 1, (32, 4)), dtype=th.float32)
        _, logp, _ = policy.evaluate_actions(normalized(raw), actions)
        _, logp_m, _ = policy.evaluate_actions(normalized(mirrored_raw),
                                               actions * th.as_tensor(act_signs).float())
    np.testing.assert_allclose(act_signs * a, a_m, atol=1e-5)
    np.testing.assert_allclose(v, v_m, atol=1e-5)
    np.testing.assert_allclose(logp.numpy(), logp_m.numpy(), atol=1e-4)
    # the plain MLP under it is not symmetric: the symmetrization is doing the work
    with th.no_grad():
        plain = policy.action_net(policy.mlp_extractor.forward_actor(normalized(raw))).numpy()
        plain_m = policy.action_net(policy.mlp_extractor.forward_actor(
            normalized(mirrored_raw))).numpy()
    assert np.abs(act_signs * plain - plain_m).max() > 1e-3


@pytest.mark.parametrize("bad, match", [
    ({"observation_signs": [1, 1]}, "observation_signs must be 8 signs"),
    ({"observation_signs": [0.5] * 8}, "observation_signs must be 8 signs"),
    ({"action_signs": [1, -1, 1]}, "action_signs must be 4 signs"),
    ({"observation_centre": [0.0] * 7}, "observation_centre must be 8 finite numbers"),
    ({"observation_centre": [np.nan] * 8}, "observation_centre must be 8 finite numbers"),
    ({"use_sde": True}, "not use_sde"),
])
def test_bad_mirror_arguments_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        _policy(**bad)


def test_a_trained_and_saved_symmetric_model_is_symmetric_with_its_saved_statistics(tmp_path):
    import stable_baselines3

    out = tmp_path / "sym"
    assert cli.main(["--out", str(out), "--timesteps", "512", "--n-envs", "2", *QUIET,
                       "--hyperparams", *TINY, "policy=MirrorSymmetricPolicy"]) == 0
    model = stable_baselines3.PPO.load(out / "model.zip", device="cpu")
    assert isinstance(model.policy, MirrorSymmetricPolicy)
    with open(out / "vecnormalize.pkl", "rb") as f:
        stats = pickle.load(f)
    assert np.abs(stats.obs_rms.mean[0]) > 1e-3  # the offset has something to do

    def act(raw):
        return model.predict(stats.normalize_obs(raw), deterministic=True)[0]

    env = gym.make("Drubble-v0")
    signs, centre, act_signs = _mirror(env)
    raw = np.stack([env.reset(seed=s)[0] for s in range(16)])
    np.testing.assert_allclose(act_signs * act(raw), act(signs * raw + (1 - signs) * centre),
                               atol=1e-5)


def test_the_symmetric_policy_needs_ppo_or_a2c_and_an_env_with_a_mirror(tmp_path):
    with pytest.raises(SystemExit, match="actor-critic policy for PPO and A2C, not sac"):
        cli.main(["--algo", "sac", "--out", str(tmp_path / "s"), "--timesteps", "256",
                    *QUIET, "--hyperparams", "policy=MirrorSymmetricPolicy"])
    with pytest.raises(SystemExit, match="DrubbleJuggle-v0 declares no mirror symmetry"):
        cli.main(["--env", "DrubbleJuggle-v0", "--out", str(tmp_path / "j"),
                    "--timesteps", "256", *QUIET, "--hyperparams", "n_envs=2",
                    "policy=MirrorSymmetricPolicy"])
    assert not (tmp_path / "s").exists() and not (tmp_path / "j").exists()
