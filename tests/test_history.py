"""The observation history (drubble_gym.wrappers): its layout, its resets in single and
native vector envs alike, the mirror it keeps, and the input it refuses."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import drubble_gym  # noqa: F401
from drubble_gym.wrappers import ObservationHistory, VectorObservationHistory, history_space

ENV_IDS = ("Drubble-v0", "DrubbleJuggle-v0")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_the_wrapped_env_passes_gymnasiums_checker(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the one warning the checker gives any wrapper: that it is one
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(ObservationHistory(gym.make(env_id).unwrapped, 3), skip_render_check=True)


def test_the_observation_is_the_last_observations_and_actions_newest_first():
    env = gym.make("Drubble-v0")
    wrapped = ObservationHistory(gym.make("Drubble-v0"), 3)
    o0, _ = env.reset(seed=5)
    h, _ = wrapped.reset(seed=5)
    assert h.shape == (3 * 8 + 3 * 4,) and h.dtype == np.float32
    np.testing.assert_array_equal(h[:24], np.tile(o0, 3))
    np.testing.assert_array_equal(h[24:], 0.0)
    a1 = np.array([0.5, -2.0, 0.1, 3.0], dtype=np.float32)  # two entries beyond the bounds
    a2 = np.array([-0.3, 0.2, 0.0, -0.4], dtype=np.float32)
    o1 = env.step(a1)[0]
    h = wrapped.step(a1)[0]
    np.testing.assert_array_equal(h[:24], np.concatenate([o1, o0, o0]))
    np.testing.assert_array_equal(h[24:], np.concatenate([np.clip(a1, -1, 1), [0] * 8]))
    o2 = env.step(a2)[0]
    h = wrapped.step(a2)[0]
    np.testing.assert_array_equal(h[:24], np.concatenate([o2, o1, o0]))
    np.testing.assert_array_equal(h[24:], np.concatenate([a2, np.clip(a1, -1, 1), [0] * 4]))
    assert wrapped.observation_space.contains(h)
    # a new episode starts a new history
    h, _ = wrapped.reset(seed=6)
    np.testing.assert_array_equal(h[24:], 0.0)
    np.testing.assert_array_equal(h[:8], h[8:16])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_the_native_vector_env_gives_what_sync_single_envs_give_across_autoresets(env_id):
    n, horizon, length = 4, 15, 4
    native = VectorObservationHistory(
        gym.make_vec(env_id, num_envs=n, max_episode_steps=horizon), length)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        max_episode_steps=horizon,
                        wrappers=[lambda e: ObservationHistory(e, length)])
    assert native.single_observation_space == sync.single_observation_space
    obs, _ = native.reset(seed=11)
    ref, _ = sync.reset(seed=11)
    np.testing.assert_array_equal(obs, ref)
    rng = np.random.default_rng(0)
    ended = 0
    for k in range(4 * horizon):
        actions = rng.uniform(-1.2, 1.2, (n, 4)).astype(np.float32)
        obs, rewards, terminated, truncated, _ = native.step(actions)
        ref, ref_rewards, *_ = sync.step(actions)
        np.testing.assert_array_equal(obs, ref, err_msg=f"step {k}")
        np.testing.assert_array_equal(rewards, ref_rewards)
        ended += int(np.sum(terminated | truncated))
    assert ended >= 2 * n  # the comparison crossed autoresets


def test_a_partial_reset_starts_only_the_masked_histories():
    venv = VectorObservationHistory(gym.make_vec("Drubble-v0", num_envs=3), 2)
    venv.reset(seed=0)
    obs = venv.step(np.full((3, 4), 0.5, dtype=np.float32))[0]
    mask = np.array([False, True, False])
    again, _ = venv.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(again[~mask], obs[~mask])
    np.testing.assert_array_equal(again[1, 16:], 0.0)
    np.testing.assert_array_equal(again[1, :8], again[1, 8:16])


def test_the_mirror_of_the_stacked_observation_is_the_tasks_on_each_part():
    env = ObservationHistory(gym.make("Drubble-v0"), 2)
    task = env.unwrapped.task.mirror_symmetry()
    mirror = env.mirror_symmetry()
    np.testing.assert_array_equal(mirror.observation_signs, np.concatenate(
        [task.observation_signs, task.observation_signs, task.action_signs,
         task.action_signs]))
    np.testing.assert_array_equal(mirror.observation_centre[:16],
                                  np.tile(task.observation_centre, 2))
    np.testing.assert_array_equal(mirror.observation_centre[16:], 0.0)
    np.testing.assert_array_equal(mirror.action_signs, task.action_signs)
    # a task without a mirror gives none
    assert gym.make("DrubbleJuggle-v0").unwrapped.task.mirror_symmetry() is None
    assert ObservationHistory(gym.make("DrubbleJuggle-v0"), 2).mirror_symmetry() is None


@pytest.mark.parametrize("length", [0, -1, 2.0, "3", True, None])
def test_a_bad_length_is_refused(length):
    with pytest.raises(ValueError, match="history length must be an integer >= 1"):
        ObservationHistory(gym.make("Drubble-v0"), length)
    with pytest.raises(ValueError, match="history length must be an integer >= 1"):
        VectorObservationHistory(gym.make_vec("Drubble-v0", num_envs=2), length)


def test_spaces_other_than_flat_boxes_are_refused():
    box = gym.spaces.Box(-1.0, 1.0, (4,))
    with pytest.raises(ValueError, match="flat Box observation spaces"):
        history_space(gym.spaces.Discrete(3), box, 2)
    with pytest.raises(ValueError, match="flat Box action spaces"):
        history_space(box, gym.spaces.Box(-1.0, 1.0, (2, 2)), 2)


# --------------------------------------------------------------------------------------------
# python -m train with observation_history: the run, its export and its policies
# --------------------------------------------------------------------------------------------
def _history_run(out, *extra: str) -> int:
    from train import cli

    return cli.main(["--out", str(out), "--timesteps", "1024", "--n-envs", "4", "--hyperparams",
                     "observation_history=3", "n_steps=128", "batch_size=128", "n_epochs=1",
                     "eval_freq=512", "checkpoint_freq=512", "n_eval_episodes=2",
                     "policy_kwargs={net_arch: [16, 16]}", *extra, "--no-progress",
                     "--video-steps", "0", "--final-eval-seeds", "3"])


def test_a_history_run_trains_exports_and_plays_its_final_evaluation_from_plain_envs(tmp_path):
    """The native vector env's stacked observations in training and the controllers that
    keep the history themselves (torch and portable) on plain envs give the same episodes."""
    import json

    from drubble_gym.benchmark.runner import run_episode
    from drubble_gym.controllers import PolicyController, PortablePolicy
    from train.policies.load import load_run_policy

    out = tmp_path / "run"
    assert _history_run(out, "vec_env=native") == 0
    final = json.loads((out / "final_eval.json").read_text())["returns"]
    torch_policy, portable = load_run_policy(out), PolicyController.from_run(out)
    assert isinstance(portable, PortablePolicy) and portable.spec.observation_history == 3
    assert portable.observation_space.shape == (8,) and not portable.acts_on_batches
    env = gym.make("Drubble-v0")
    played = [run_episode(env, torch_policy, seed=s)["return"] for s in range(3)]
    np.testing.assert_allclose(played, final, rtol=0, atol=1e-9)
    exported = [run_episode(env, portable, seed=s)["return"] for s in range(3)]
    np.testing.assert_allclose(exported, final, rtol=0, atol=1e-3)
    with pytest.raises(ValueError, match="observation history acts on one"):
        portable.act(np.zeros((2, 8), dtype=np.float32))


def test_history_is_refused_with_a_residual_or_of_a_bad_length(tmp_path):
    with pytest.raises(SystemExit, match="does not combine with --residual"):
        _history_run(tmp_path / "a", "--residual", "lqr")
    with pytest.raises(SystemExit, match="observation_history must be a non-negative integer"):
        _history_run(tmp_path / "b", "observation_history=-2")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_export_check_compares_the_networks_on_the_same_stacked_observations():
    """A history policy's export is checked on the torch controller's own stacked
    observations: an offset of 5e-6 in its actions shows as 5e-6, not compounded through
    two histories that each feed back their own actions."""
    from dataclasses import replace

    from drubble_gym.controllers.portable import Layer, PolicySpec, PortablePolicy
    from drubble_gym.wrappers import ControllerHistory
    from train.policies.export import largest_difference

    k, n, m = 3, 8, 4
    rng = np.random.default_rng(0)
    width = k * (n + m)
    weight = rng.normal(0.0, 0.3, (m, width))
    weight[:, k * n:] = 3.0 * np.eye(m).repeat(k, axis=1)  # large gain on the past actions
    spec = PolicySpec(env_id="Drubble-v0", observation_low=-np.ones(width),
                      observation_high=np.ones(width), action_low=-np.ones(m),
                      action_high=np.ones(m), layers=[Layer(weight, np.zeros(m))],
                      observation_history=k)
    flat = PortablePolicy(replace(spec, observation_history=0))

    class Controller:
        history = ControllerHistory(k, n, gym.spaces.Box(-1.0, 1.0, (m,)))

        def reset(self):
            self.history.restart()

        def act(self, obs):
            action = flat.act(self.history.stacked(obs)) + np.float32(5e-6)
            self.history.record(action)
            return action

    observations = rng.normal(0.0, 0.01, (500, n)).astype(np.float32)
    assert largest_difference(spec, Controller(), observations) == pytest.approx(5e-6, rel=0.2)
