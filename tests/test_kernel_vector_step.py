"""The native vector step's fast paths give the single env's steps to the last bit.

* Drubble-v0's vector step integrates blocks of ``LANES`` envs through the lane
  kernel; with several blocks, a partial last block and envs skipped in the
  middle of a block (autoresets), every observation, reward, flag and info
  equals the single envs' (``SyncVectorEnv``) bit for bit, with and without
  disturbances (the plain path and the general one).
* The starts draw through ``UniformBox``: the same numbers as ``rng.uniform``
  with the same bounds, leaving the generator in the same state, so the starts
  of every env are those of the formula in the task's docstring.
* Actions reach the kernels as float32 or float64 arrays or anything
  convertible, with the same steps; a non-finite action is refused before any
  env moves.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from conftest import DISTURBED, lockstep
from numba import njit

from drubble_gym import dynamics as dy
from drubble_gym.envs import drubble, juggle
from drubble_gym.shell.batch import UniformBox

BLOCKS_AND_A_BIT = 2 * drubble.LANES + 6  # two full blocks and a partial one


@pytest.mark.parametrize("kwargs", [{}, DISTURBED], ids=["plain", "disturbed"])
@pytest.mark.parametrize("env_id", ["Drubble-v0", "DrubbleJuggle-v0"])
def test_vector_step_equals_single_envs_across_blocks_and_skips(env_id, kwargs):
    n, horizon = BLOCKS_AND_A_BIT, 40
    native = gym.make_vec(env_id, num_envs=n, max_episode_steps=horizon, **kwargs)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        max_episode_steps=horizon, **kwargs)
    skipped_mid_block = 0
    for _, prev_done, info, ref_info in lockstep(native, sync, seed=7, action_seed=1):
        running = info["_Q"]
        for key in ("Q", "seat_position"):
            if key in ref_info:
                np.testing.assert_array_equal(info[key][running], ref_info[key][running])
        # An env skipped while others of its block step (not a block's first or last).
        position = np.arange(n) % drubble.LANES
        inside = (position > 0) & (position < drubble.LANES - 1)
        skipped_mid_block += int((prev_done & inside).sum())
    assert skipped_mid_block >= 5, skipped_mid_block
    native.close()
    sync.close()


@pytest.mark.parametrize("shape", [(1,), (8,), (10,), (3, 4)])
def test_uniform_box_draws_what_rng_uniform_draws(shape):
    boxes = np.random.default_rng(0)
    for seed in range(40):
        low = boxes.uniform(-100.0, 100.0, shape)
        high = low + boxes.uniform(0.0, 50.0, shape)
        ours, numpys = np.random.default_rng(seed), np.random.default_rng(seed)
        box = UniformBox(low, high)
        for _ in range(5):
            np.testing.assert_array_equal(box.draw(ours), numpys.uniform(low, high))
        assert ours.bit_generator.state == numpys.bit_generator.state


@pytest.mark.parametrize(("low", "high"), [((0.0, 1.0), (1.0,)), ((0.0,), (np.inf,)),
                                           ((1.0,), (0.0,))])
def test_uniform_box_refuses_bad_bounds(low, high):
    with pytest.raises(ValueError, match="uniform box"):
        UniformBox(low, high)


def test_drubble_starts_are_those_of_rng_uniform():
    n = 5
    venv = gym.make_vec("Drubble-v0", num_envs=n)
    venv.reset(seed=11)
    rest = dy.equilibrium()
    centre = np.array([0.0, rest[1], rest[2], 0.0, 0.0, 0.0, 0.0, 0.0])
    for i in range(n):
        rng = np.random.default_rng(11 + i)
        want = centre + rng.uniform(-drubble.START_HALF_WIDTHS, drubble.START_HALF_WIDTHS)
        np.testing.assert_array_equal(venv.unwrapped.states[i], want)


def test_juggle_starts_are_those_of_rng_uniform():
    n = 5
    venv = gym.make_vec("DrubbleJuggle-v0", num_envs=n)
    venv.reset(seed=3)
    rest = dy.equilibrium(x=juggle.PLAYER_X)
    for i in range(n):
        rng = np.random.default_rng(3 + i)
        state = rest + rng.uniform(-juggle.START_HALF_WIDTHS, juggle.START_HALF_WIDTHS)
        angle, speed = rng.uniform((juggle.THROW_ANGLES[0], juggle.THROW_SPEEDS[0]),
                                   (juggle.THROW_ANGLES[1], juggle.THROW_SPEEDS[1]))
        np.testing.assert_array_equal(venv.unwrapped.states[i], state)
        np.testing.assert_array_equal(venv.unwrapped.balls[i], juggle.throw_ball(angle, speed))


@pytest.mark.parametrize("env_id", ["Drubble-v0", "DrubbleJuggle-v0"])
def test_actions_of_any_float_type_give_the_same_steps(env_id):
    n = 4
    envs = [gym.make_vec(env_id, num_envs=n) for _ in range(3)]
    for venv in envs:
        venv.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        actions = rng.uniform(-1.5, 1.5, (n, 4)).astype(np.float32)
        results = [envs[0].step(actions), envs[1].step(actions.astype(np.float64)),
                   envs[2].step(actions.tolist())]
        for got in results[1:]:
            for x, y in zip(got[:4], results[0][:4]):
                np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_non_finite_action_anywhere_moves_no_env(dtype):
    n = BLOCKS_AND_A_BIT
    venv = gym.make_vec("Drubble-v0", num_envs=n)
    venv.reset(seed=0)
    before = venv.unwrapped.states
    actions = np.zeros((n, 4), dtype=dtype)
    actions[n - 1, 3] = np.nan
    with pytest.raises(ValueError, match=rf"finite.*\[{n - 1}\]"):
        venv.step(actions)
    np.testing.assert_array_equal(venv.unwrapped.states, before)


@njit
def _compiled_hypot(a, b):
    return math.hypot(a, b)  # the C library's, as in the kernels (not CPython's own)


def test_the_seat_of_the_vector_step_is_the_generated_seat_position():
    from drubble_gym import generated_dynamics as gen

    rng = np.random.default_rng(5)
    task = drubble.DrubbleTask()
    cfg = task.kernel_config()[0]
    p = task.params.vector
    for _ in range(2000):
        state = np.concatenate([rng.uniform(-20.0, 20.0, 1), rng.uniform(0.2, 4.0, 1),
                                rng.uniform(0.25, 3.0, 1), rng.uniform(-1.6, 1.6, 1),
                                rng.uniform(-30.0, 30.0, 4)])
        theta = state[3]
        error, seat_x, seat_y = drubble._seat_error(state, p, cfg, math.sin(theta),
                                                    math.cos(theta))
        assert (seat_x, seat_y) == gen.seat_position(state, p)
        assert error == _compiled_hypot(seat_x - task.target_x, seat_y - task.target_y)
