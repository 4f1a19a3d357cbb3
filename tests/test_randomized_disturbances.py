"""Disturbance keywords given as ranges ``(low, high)``: each episode draws its levels.

A number is the level of every episode, as before; a range draws the episode's
level at reset from the env's generator, in the single env and the native
vector env alike, and every info reports the draw (``info["disturbance"]``).
"""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import (
    DISTURBED,
    ENV_IDS,
    VECTOR_IDS,
    no_stray_tracebacks,
    pumping_actions,
    still_partner,
)
from gymnasium.utils.env_checker import check_env

from drubble_gym import generated_dynamics as gen
from drubble_gym.envs import drubble, juggle
from drubble_gym.shell.batch import EnvBatch
from drubble_gym.shell.disturbances import DISTURBANCE_NAMES, MAX_ACTION_DELAY

#: Every axis randomized (the example of the docs, with the torque noises).
RANGES = dict(observation_noise_std=(0.0, 0.02), push_rate=(0.0, 0.5), push_impulse=(0.0, 25.0),
              param_spread=(0.0, 0.3), action_delay=(0, 5), actuator_time_constant=(0.0, 0.1),
              torque_noise_mul=(0.0, 0.1), torque_noise_add=(0.0, 0.02))
#: Wider ranges, every actuator and noise axis up to an extreme, for the finiteness checks
#: (a plant spread far beyond 0.3 can make a start terminal, which a reset refuses).
EXTREME = dict(observation_noise_std=(0.0, 0.5), push_rate=(0.0, 20.0), push_impulse=(0.0, 100.0),
               param_spread=(0.0, 0.3), action_delay=(0, MAX_ACTION_DELAY),
               actuator_time_constant=(0.0, 1.0), torque_noise_mul=(0.0, 1.0),
               torque_noise_add=(0.0, 1.0))


def _episode(env: gym.Env, seed: int, steps: int) -> tuple[list, list]:
    """``steps`` steps of big random actions (resetting after an episode ends): everything
    the env returned but the disturbance reports, and the reports."""
    obs, info = env.reset(seed=seed)
    results, reports = [obs], [info.get("disturbance")]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-2, 2, 4))
        reports.append(info.pop("disturbance", None))
        results += [obs, reward, terminated, truncated, info]
        if terminated or truncated:
            obs, info = env.reset()
            results.append(obs)
            reports.append(info.get("disturbance"))
    return results, reports


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


# --------------------------------------------------------------------------------------------
# a number, and a degenerate range
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_degenerate_range_runs_exactly_as_its_number(env_id):
    """(v, v) draws nothing: the run is the number v's to the last bit, generator included;
    only the reports differ (a number reports nothing)."""
    degenerate = {name: (value, value) for name, value in DISTURBED.items()}
    fixed_env = gym.make(env_id, **DISTURBED, **still_partner(env_id))
    range_env = gym.make(env_id, **degenerate, **still_partner(env_id))
    fixed, fixed_reports = _episode(fixed_env, 4, 120)
    ranged, range_reports = _episode(range_env, 4, 120)
    assert len(fixed) == len(ranged)
    assert all(_equal(a, b) for a, b in zip(fixed, ranged))
    assert fixed_env.unwrapped.np_random.bit_generator.state == \
        range_env.unwrapped.np_random.bit_generator.state
    assert set(fixed_reports) == {None}
    assert all(report == DISTURBED for report in range_reports)


def test_numbers_keep_their_types_and_ranges_become_tuples():
    task = drubble.DrubbleTask.from_kwargs(action_delay=np.int64(2), push_rate=1,
                                           param_spread=[0, 0.2], torque_noise_add=(0.01, 0.01))
    assert task.action_delay == 2 and type(task.action_delay) is int
    assert task.push_rate == 1.0 and type(task.push_rate) is float
    assert task.param_spread == (0.0, 0.2) and type(task.param_spread[0]) is float
    assert task.torque_noise_add == (0.01, 0.01)
    assert task.randomized and task.disturbances.ranged == ("param_spread", "torque_noise_add")
    assert hash(task) == hash(drubble.DrubbleTask.from_kwargs(
        action_delay=2, push_rate=1.0, param_spread=(0.0, 0.2), torque_noise_add=(0.01, 0.01)))
    assert not drubble.DrubbleTask.from_kwargs(**DISTURBED).randomized
    assert drubble.DrubbleTask.from_kwargs(action_delay=(1, 3)).action_delay == (1, 3)


@pytest.mark.parametrize("task_class", [drubble.DrubbleTask, juggle.JuggleTask])
def test_ranges_whose_upper_ends_are_zero_keep_the_plain_path_and_batched_starts(task_class):
    zeros = {name: (0, 0) if name == "action_delay" else (0.0, 0.0) for name in DISTURBANCE_NAMES}
    task = task_class.from_kwargs(**zeros)
    shell = task.kernel_config()[0]["shell"]
    assert shell["actuators_ideal"] and not shell["pushes"] and not shell["observation_noise"]
    assert task.starts_in_batches and not task.draws_per_step
    assert EnvBatch(task, 3)._start_constants is not None
    assert task.kernel_config().tobytes() == task_class().kernel_config().tobytes()
    env_id = task_class.env_id
    default, _ = _episode(gym.make(env_id), 2, 60)
    zero, reports = _episode(gym.make(env_id, **zeros), 2, 60)
    assert len(default) == len(zero) and all(_equal(a, b) for a, b in zip(default, zero))
    assert all(report == {name: 0 for name in DISTURBANCE_NAMES} for report in reports)


# --------------------------------------------------------------------------------------------
# the draws
# --------------------------------------------------------------------------------------------
def _reset_draws(seed: int, resets: int) -> tuple[list[dict], list]:
    env = gym.make("Drubble-v0", **RANGES)
    reports, plants = [env.reset(seed=seed)[1]["disturbance"]], [env.unwrapped.plant]
    for _ in range(resets - 1):
        reports.append(env.reset()[1]["disturbance"])
        plants.append(env.unwrapped.plant)
    return reports, plants


def test_draws_cover_every_range_and_repeat_with_the_seed():
    n = 600
    reports, plants = _reset_draws(3, n)
    assert reports == _reset_draws(3, n)[0]
    assert reports != _reset_draws(4, n)[0]
    assert all(list(report) == list(RANGES) for report in reports)  # the draw order
    for name, (low, high) in RANGES.items():
        values = np.array([report[name] for report in reports])
        assert values.min() >= low and values.max() <= high, name
        if name == "action_delay":
            assert all(type(report[name]) is int for report in reports)
            counts = np.bincount(values, minlength=high + 1)[low:]
            expected = n / (high - low + 1)
            assert np.all(np.abs(counts - expected) < 4 * math.sqrt(expected)), counts
            continue
        span = high - low
        assert values.min() < low + 0.02 * span and values.max() > high - 0.02 * span, name
        assert abs(values.mean() - (low + high) / 2) < 4 * span / math.sqrt(12 * n), name
        assert abs(np.mean(values < low + span / 4) - 0.25) < 4 * math.sqrt(0.25 * 0.75 / n)
    # the plant is drawn with the episode's spread
    nominal = drubble.DrubbleTask().params
    for report, plant in zip(reports, plants):
        factors = [getattr(plant, k) / getattr(nominal, k) for k in gen.PARAMETER_NAMES]
        assert np.all(np.abs(np.array(factors) - 1.0) <= report["param_spread"] * (1 + 1e-12))


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_the_vector_env_is_single_envs_draw_for_draw(env_id):
    """The native vector env against SyncVectorEnv over single envs with the same seeds:
    observations, rewards, flags, every info (the nested reports and their masks included),
    the records' levels, through autoresets and a masked reset."""
    n, horizon = 6, 25
    kwargs = dict(RANGES, max_episode_steps=horizon)
    native = gym.make_vec(env_id, num_envs=n, **kwargs)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kwargs)
    obs, info = native.reset(seed=11)
    ref, ref_info = sync.reset(seed=11)
    np.testing.assert_array_equal(obs, ref)
    assert _equal(info, ref_info) and info["_disturbance"].all()
    rng = np.random.default_rng(0)
    resets = 0
    for k in range(4 * horizon):
        actions = pumping_actions(obs, rng)
        resets += int(native.unwrapped._prev_done.sum())
        obs, rewards, terminated, truncated, info = native.step(actions)
        ref, ref_rewards, ref_terminated, ref_truncated, ref_info = sync.step(actions)
        for a, b in ((obs, ref), (rewards, ref_rewards), (terminated, ref_terminated),
                     (truncated, ref_truncated)):
            np.testing.assert_array_equal(a, b, err_msg=f"step {k}")
        assert _equal(info["disturbance"], ref_info["disturbance"]), k
        np.testing.assert_array_equal(info["_disturbance"], ref_info["_disturbance"])
        assert info["_disturbance"].all()
        if k == 2 * horizon:
            mask = np.arange(n) % 2 == 0
            obs, info = native.reset(options={"reset_mask": mask})
            ref, ref_info = sync.reset(options={"reset_mask": mask})
            np.testing.assert_array_equal(obs, ref)
            assert _equal(info, ref_info)
            np.testing.assert_array_equal(info["_disturbance"], mask)
    assert resets >= n
    records = native.unwrapped._batch.records["disturbance"]
    for i, env in enumerate(sync.envs):
        assert records[i].tobytes() == env.unwrapped._batch.records["disturbance"][0].tobytes()
    native.close()
    sync.close()


@pytest.mark.parametrize("kwargs", [dict(action_delay=(0, 5)),
                                    dict(action_delay=(2, 2), actuator_time_constant=(0, 0.1))],
                         ids=["delay", "delay-and-lag"])
@pytest.mark.parametrize("env_id", ["Drubble-v0", "DrubbleJuggle-v0"])
def test_ranged_actuators_keep_the_batched_starts(env_id, kwargs):
    """Delay and lag ranges draw no step's numbers: the starts stay batched, and equal the
    per-env starts (records, observations, reports, generators)."""
    task = {"Drubble-v0": drubble.DrubbleTask, "DrubbleJuggle-v0": juggle.JuggleTask}[
        env_id].from_kwargs(**kwargs)
    assert task.starts_in_batches
    n = 40
    batched, per_env = EnvBatch(task, n), EnvBatch(task, n)
    per_env._start_constants = None
    for indices in (list(range(n)), [0, 5, 39]):
        rngs_a = [np.random.default_rng(7 + i) for i in indices]
        rngs_b = [np.random.default_rng(7 + i) for i in indices]
        batched.start(indices, rngs_a, [{}] * len(indices))
        per_env.start(indices, rngs_b, [{}] * len(indices))
        np.testing.assert_array_equal(batched.records.view(np.uint8),
                                      per_env.records.view(np.uint8))
        np.testing.assert_array_equal(batched.obs, per_env.obs)
        assert all(batched.report(i) == per_env.report(i) for i in range(n))
        assert all(a.bit_generator.state == b.bit_generator.state
                   for a, b in zip(rngs_a, rngs_b))
    drawn = "actuator_time_constant" if "actuator_time_constant" in kwargs else "action_delay"
    assert len(set(batched.levels[drawn].tolist())) > 1


@pytest.mark.parametrize("kwargs", [dict(param_spread=(0.0, 0.1)),
                                    dict(observation_noise_std=(0.0, 0.01)),
                                    dict(push_rate=(0.0, 1.0), push_impulse=5.0),
                                    dict(torque_noise_mul=(0.0, 0.1)), RANGES])
def test_ranges_that_sample_the_plant_or_draw_in_steps_take_the_per_env_starts(kwargs):
    assert not drubble.DrubbleTask.from_kwargs(**kwargs).starts_in_batches
    assert drubble.DrubbleTask.from_kwargs(param_spread=(0.0, 0.0)).starts_in_batches


# --------------------------------------------------------------------------------------------
# each axis acts at the episode's level
# --------------------------------------------------------------------------------------------
def test_an_episode_whose_drawn_delay_is_3_applies_commands_3_steps_late():
    env = gym.make("Drubble-v0", action_delay=(0, 5))
    seed = next(s for s in range(100) if env.reset(seed=s)[1]["disturbance"]["action_delay"] == 3)
    env.reset(seed=seed)
    q_max = env.unwrapped.task.params.q_max
    applied = []
    for k in range(10):
        command = np.array([0.0, 0.5 if k >= 2 else 0.0, 0.0, 0.0], np.float32)
        applied.append(env.step(command)[4]["Q"][1])
    np.testing.assert_array_equal(applied, [0.0] * 5 + [0.5 * q_max[1]] * 5)


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_each_vector_env_applies_commands_its_own_drawn_delay_late(env_id):
    n = 24
    venv = gym.make_vec(env_id, num_envs=n, action_delay=(0, 6), **still_partner(env_id))
    delays = venv.reset(seed=2)[1]["disturbance"]["action_delay"]
    assert len(set(delays.tolist())) >= 5
    first = np.full(n, -1)
    for k in range(12):
        command = np.zeros((n, 4), np.float32)
        command[:, 1] = 0.5 if k >= 2 else 0.0
        info = venv.step(command)[4]
        assert info["_Q"].all()
        np.testing.assert_array_equal(info["disturbance"]["action_delay"], delays)
        first[(first < 0) & (info["Q"][:, 1] != 0.0)] = k
    np.testing.assert_array_equal(first, 2 + delays)


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_each_vector_env_lags_with_its_own_drawn_time_constant(env_id):
    n = 16
    venv = gym.make_vec(env_id, num_envs=n, actuator_time_constant=(0.02, 0.2),
                        **still_partner(env_id))
    tau = venv.reset(seed=5)[1]["disturbance"]["actuator_time_constant"]
    task = venv.unwrapped.task
    command = np.zeros((n, 4), np.float32)
    command[:, 3] = 1.0  # a unit step in the wrist command from the first step
    applied = np.array([venv.step(command)[4]["Q"][:, 3] for _ in range(20)]) / task.params.q_max[3]
    t = task.step_time * np.arange(1, 21)[:, None]
    np.testing.assert_allclose(applied, 1.0 - np.exp(-t / tau[None, :]), rtol=1e-12)


def test_each_vector_env_has_its_own_drawn_torque_noise():
    n, steps = 64, 10
    venv = gym.make_vec("Drubble-v0", num_envs=n, torque_noise_mul=(0.02, 0.2),
                        torque_noise_add=(0.005, 0.05))
    levels = venv.reset(seed=1)[1]["disturbance"]
    mul, add = levels["torque_noise_mul"], levels["torque_noise_add"]
    q_max = venv.unwrapped.task.params.q_max
    command = np.tile([0.5, 0.0, 0.0, 0.0], (n, 1)).astype(np.float32)
    applied = []
    for _ in range(steps):
        info = venv.step(command)[4]
        assert info["_Q"].all()
        applied.append(info["Q"] / q_max)
    applied = np.array(applied)  # (steps, n, 4)
    # Qy = add N (nothing commanded); Qx = 0.5 (1 + mul N1) + add N2
    z_add = applied[:, :, 1] / add
    z_x = (applied[:, :, 0] - 0.5) / np.hypot(0.5 * mul, add)
    assert z_add.std() == pytest.approx(1.0, rel=0.12)
    assert z_x.std() == pytest.approx(1.0, rel=0.12)
    assert np.corrcoef(applied[:, :, 1].std(axis=0), add)[0, 1] > 0.8


def test_each_vector_env_has_its_own_drawn_observation_noise():
    n = 64
    venv = gym.make_vec("Drubble-v0", num_envs=n, observation_noise_std=(0.005, 0.05))
    obs, info = venv.reset(seed=8)
    std = info["disturbance"]["observation_noise_std"]
    noise = [obs - venv.unwrapped.states.astype(np.float32)]
    for _ in range(4):
        obs = venv.step(np.zeros((n, 4), np.float32))[0]
        noise.append(obs - venv.unwrapped.states.astype(np.float32))
    z = np.array(noise) / std[None, :, None]
    assert z.std() == pytest.approx(1.0, rel=0.08)
    assert np.corrcoef(np.array(noise).std(axis=(0, 2)), std)[0, 1] > 0.9


def _rest_starts(n: int, **kwargs) -> tuple[gym.vector.VectorEnv, dict]:
    """A Drubble-v0 vector env started with every env at the nominal rest state."""
    venv = gym.make_vec("Drubble-v0", num_envs=n, **kwargs)
    rest = drubble.DrubbleTask()._nominal_rest
    return venv, venv.reset(seed=3, options={"state": rest})[1]


def test_each_vector_env_is_pushed_at_its_own_drawn_rate():
    n = 2048
    venv, info = _rest_starts(n, push_rate=(0.0, 5.0), push_impulse=30.0)
    rate = info["disturbance"]["push_rate"]
    x_dot = venv.step(np.zeros((n, 4), np.float32))[0][:, 4]
    kicked = np.abs(x_dot) > 0.1  # a 30 N s push changes x_dot by ~0.6 m/s; at rest it is 0
    p = -np.expm1(-rate * venv.unwrapped.task.step_time)
    assert abs(kicked.sum() - p.sum()) < 4 * math.sqrt((p * (1 - p)).sum())
    assert rate[kicked].mean() > 2.9  # E[rate | kicked] = E[rate^2] / E[rate] = 3.3 > 2.5


def test_each_vector_env_is_pushed_with_its_own_drawn_impulse():
    n = 64
    venv, info = _rest_starts(n, push_rate=1e4, push_impulse=(5.0, 40.0))  # a push every step
    impulse = info["disturbance"]["push_impulse"]
    x_dot = venv.step(np.zeros((n, 4), np.float32))[0][:, 4]
    ratio = np.abs(x_dot) / impulse
    assert ratio.std() < 0.02 * ratio.mean()
    assert (x_dot > 0).any() and (x_dot < 0).any()  # a random sign


# --------------------------------------------------------------------------------------------
# Gymnasium's checker, no NaN, copies
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker_on_a_randomized_env(env_id):
    env = gym.make(env_id, **RANGES)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_no_nan_leaves_a_randomized_env(env_id):
    n = 32
    venv = gym.make_vec(env_id, num_envs=n, max_episode_steps=80, **EXTREME)
    obs, _ = venv.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        obs, rewards, _, _, info = venv.step(pumping_actions(obs, rng))
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        for key, value in info.items():
            # the juggle env's landing_x is NaN by its manual when the ball has no landing
            if isinstance(value, np.ndarray) and value.dtype.kind == "f" and key != "landing_x":
                assert np.isfinite(value[info[f"_{key}"]]).all(), key
        for value in info["disturbance"].values():
            assert np.isfinite(value).all()
    env = gym.make(env_id, **EXTREME)
    results, reports = _episode(env, 0, 200)
    for value in results:
        if isinstance(value, np.ndarray):
            assert np.isfinite(value).all()
    assert all(all(math.isfinite(v) for v in report.values()) for report in reports)


def test_a_copied_randomized_vector_env_runs_on_the_same():
    venv = gym.make_vec("Drubble-v0", num_envs=8, max_episode_steps=15, **RANGES)
    venv.reset(seed=0)
    zeros = np.zeros((8, 4), np.float32)
    for _ in range(10):
        venv.step(zeros)
    for twin in (copy.deepcopy(venv), pickle.loads(pickle.dumps(venv))):
        for _ in range(10):  # through the autoresets at step 15
            a, b = venv.step(zeros), twin.step(zeros)
            np.testing.assert_array_equal(a[0], b[0])
            assert _equal(a[4]["disturbance"], b[4]["disturbance"])
        venv.reset(seed=0)
        for _ in range(10):
            venv.step(zeros)


# --------------------------------------------------------------------------------------------
# bad ranges
# --------------------------------------------------------------------------------------------
BAD = [
    ("push_rate", (0.5, 0.1), ValueError, "low end"),
    ("observation_noise_std", (0.0, 0.1, 0.2), ValueError, "two numbers"),
    ("push_impulse", [5.0], ValueError, "two numbers"),
    ("torque_noise_mul", (-0.1, 0.2), ValueError, "non-negative"),
    ("actuator_time_constant", (0.0, math.inf), ValueError, "finite"),
    ("torque_noise_add", (0.0, math.nan), ValueError, "finite"),
    ("push_rate", ("0", 1.0), TypeError, "number"),
    ("param_spread", (0.0, 1.0), ValueError, "below 1"),
    ("param_spread", "0.1", TypeError, "number"),
    ("action_delay", (0, MAX_ACTION_DELAY + 1), ValueError, "integer number of control steps"),
    ("action_delay", (0, 2.5), ValueError, "integer number of control steps"),
    ("action_delay", (True, 2), ValueError, "integer number of control steps"),
    ("action_delay", (3, 1), ValueError, "low end"),
    ("action_delay", (-1, 2), ValueError, "integer number of control steps"),
]


@pytest.mark.parametrize(("name", "value", "error", "match"), BAD,
                         ids=[f"{name}={value!r}" for name, value, *_ in BAD])
def test_bad_ranges_are_refused_naming_keyword_and_value(name, value, error, match):
    for make in (lambda: gym.make("Drubble-v0", **{name: value}),
                 lambda: gym.make_vec("DrubbleJuggle-v0", num_envs=2, **{name: value})):
        with pytest.raises(error, match=match) as caught:
            make()
        message = str(caught.value)
        assert name in message and (repr(value) in message or str(value) in message), message


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_a_refused_range_leaves_no_stray_traceback(env_id):
    with no_stray_tracebacks():
        for name, value, error, _ in BAD:
            with pytest.raises(error):
                gym.make_vec(env_id, num_envs=2, **{name: value})


def test_every_disturbance_keyword_takes_a_range():
    task = drubble.DrubbleTask.from_kwargs(**RANGES)
    assert task.disturbances.ranged == DISTURBANCE_NAMES == tuple(RANGES)
