"""Starts without options in one compiled call (``TaskKernels.start_many``) are the
per-env Python starts (``Task.start`` then ``start_one``) to the last bit.

The per-env path is what an ``EnvBatch`` takes when it has no start constants
(``_start_constants = None``), so each test runs the same starts both ways:
the records (every byte), observations, plants and the generators' states after
the draws must agree, for a subset of envs, and in a vector env whose envs
autoreset in the middle of the lane blocks.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import DISTURBED, lockstep

from drubble_gym.envs import drubble, juggle
from drubble_gym.shell.batch import EnvBatch

TASKS = {"Drubble-v0": drubble.DrubbleTask, "DrubbleJuggle-v0": juggle.JuggleTask}
BLOCKS_AND_A_BIT = 2 * drubble.LANES + 6


def _per_env(batch: EnvBatch) -> EnvBatch:
    batch._start_constants = None
    return batch


@pytest.mark.parametrize("kwargs", [{}, {"target_x": 3.0, "mp": 65.0}], ids=["nominal", "moved"])
@pytest.mark.parametrize("env_id", ["Drubble-v0", "DrubbleJuggle-v0"])
def test_batched_starts_equal_the_per_env_starts(env_id, kwargs):
    if env_id == "DrubbleJuggle-v0":
        kwargs = {k: v for k, v in kwargs.items() if k != "target_x"}
    task = TASKS[env_id].from_kwargs(**kwargs)
    assert task.starts_in_batches
    n = 70
    batched, per_env = EnvBatch(task, n), _per_env(EnvBatch(task, n))
    assert batched._start_constants is not None
    for round_, indices in enumerate([list(range(n)), [0, 3, 4, 31, 32, 33, 69], [17]]):
        seeds = [100 * round_ + i for i in indices]
        rngs_a = [np.random.default_rng(s) for s in seeds]
        rngs_b = [np.random.default_rng(s) for s in seeds]
        batched.steps[:] = per_env.steps[:] = 5
        batched.start(indices, rngs_a, [{}] * len(indices))
        per_env.start(indices, rngs_b, [{}] * len(indices))
        np.testing.assert_array_equal(batched.records.view(np.uint8),
                                      per_env.records.view(np.uint8))
        np.testing.assert_array_equal(batched.obs, per_env.obs)
        np.testing.assert_array_equal(batched.p, per_env.p)
        np.testing.assert_array_equal(batched.steps, per_env.steps)
        assert batched.plants == per_env.plants
        for a, b in zip(rngs_a, rngs_b):
            assert a.bit_generator.state == b.bit_generator.state
            assert a.random() == b.random()
    assert not np.all(batched.records["player"] == batched.records["player"][0])


@pytest.mark.parametrize("env_id", ["Drubble-v0", "DrubbleJuggle-v0"])
def test_vector_env_with_batched_autoresets_equals_per_env_starts(env_id):
    n, horizon = BLOCKS_AND_A_BIT, 40
    batched = gym.make_vec(env_id, num_envs=n, max_episode_steps=horizon)
    per_env = gym.make_vec(env_id, num_envs=n, max_episode_steps=horizon)
    _per_env(per_env.unwrapped._batch)
    resets_mid_block = 0
    for k, resetting, info, ref_info in lockstep(batched, per_env, seed=5, action_seed=2):
        assert info.keys() == ref_info.keys()
        for key in info:
            np.testing.assert_array_equal(info[key], ref_info[key], err_msg=f"{key}, step {k}")
        position = np.arange(n) % drubble.LANES
        resets_mid_block += int((resetting & (position > 0) & (position < drubble.LANES - 1)
                                 ).sum())
    np.testing.assert_array_equal(batched.unwrapped._batch.records.view(np.uint8),
                                  per_env.unwrapped._batch.records.view(np.uint8))
    assert resets_mid_block >= 5, resets_mid_block
    batched.close()
    per_env.close()


@pytest.mark.parametrize("kwargs", [{"param_spread": 0.1}, {"observation_noise_std": 0.01},
                                    {"push_rate": 1.0, "push_impulse": 5.0}, DISTURBED])
@pytest.mark.parametrize("env_id", ["Drubble-v0", "DrubbleJuggle-v0"])
def test_no_batched_starts_when_the_plant_is_sampled_or_a_step_draws(env_id, kwargs):
    task = TASKS[env_id].from_kwargs(**kwargs)
    assert not task.starts_in_batches
    assert EnvBatch(task, 3)._start_constants is None


def test_a_terminal_batched_start_raises_and_changes_no_env():
    task = drubble.DrubbleTask()
    batch = EnvBatch(task, 4)
    batch.start([0, 1, 2, 3], [np.random.default_rng(i) for i in range(4)], [{}] * 4)
    before = batch.records.copy(), batch.obs.copy()
    far = batch._start_constants.copy()
    far[0] += drubble.X_LIMIT + 10.0  # every start out of bounds
    batch._start_constants = far
    with pytest.raises(ValueError, match=r"(?s)env 2: .*already terminal \(out_of_bounds\)"):
        batch.start([2, 3], [np.random.default_rng(9), np.random.default_rng(10)], [{}, {}])
    np.testing.assert_array_equal(batch.records.view(np.uint8), before[0].view(np.uint8))
    np.testing.assert_array_equal(batch.obs, before[1])
