"""Tests of the environment shell (drubble_gym.shell) that hold for every task."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import DISTURBED, ENV_IDS, VECTOR_IDS, no_stray_tracebacks, still_partner

import drubble_gym
from drubble_gym.shell import Task, TaskEnv, TaskVectorEnv
from drubble_gym.shell.task import MAX_SUBSTEPS


def _rng_state(env: gym.Env) -> dict:
    return env.unwrapped.np_random.bit_generator.state


def _terminal_state(env_id: str) -> np.ndarray:
    """A player state beyond the arm limit (terminal for every task)."""
    return np.array([5.0, 1.1, 3.5, 0.0, 0.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_every_env_is_a_task_env_of_its_task(env_id):
    env = gym.make(env_id)
    assert isinstance(env.unwrapped, TaskEnv)
    assert isinstance(env.unwrapped.task, Task)
    assert env.unwrapped.task.env_id == env_id
    # The env owns its episode length: the registry wraps it in no TimeLimit.
    assert gym.registry[env_id].max_episode_steps is None
    assert not any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(env))


def _wrappers(env: gym.Env) -> list[gym.Env]:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(env)
        env = env.env
    return out


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_every_vector_env_is_a_task_vector_env(env_id):
    venv = gym.make_vec(env_id, num_envs=2)
    assert isinstance(venv, TaskVectorEnv)
    assert venv.max_episode_steps == gym.make(env_id).unwrapped.task.episode_steps


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_episode_length_follows_time_limit(env_id):
    env = gym.make(env_id, time_limit=0.5)
    steps = env.unwrapped.task.episode_steps
    assert steps == int(np.ceil(0.5 / env.unwrapped.task.step_time - 1e-9))
    env.reset(seed=0)
    for k in range(1, steps + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
        if terminated:
            pytest.skip("terminated before the time limit")
        assert truncated == (k == steps)
    # gymnasium's max_episode_steps still truncates earlier, as a TimeLimit
    env = gym.make(env_id, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4, np.float32))[3] for _ in range(3)]
    assert flags == [False, False, True]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_refused_reset_changes_nothing(env_id):
    env = gym.make(env_id)
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.full(4, 0.3, np.float32))
    state, rng = env.unwrapped.state, _rng_state(env)
    seed_before = env.unwrapped.np_random_seed
    bad_options = [{"state": _terminal_state(env_id)}, {"state": np.zeros(7)},
                   {"state": [np.nan] * 8}, {"unknown": 1}]
    for options in bad_options:
        with pytest.raises(ValueError):
            env.reset(seed=99, options=options)
        np.testing.assert_array_equal(env.unwrapped.state, state)
        assert _rng_state(env) == rng
        assert env.unwrapped.np_random_seed == seed_before
    # ... and the episode goes on as if nothing had happened
    twin = gym.make(env_id)
    twin.reset(seed=3)
    for _ in range(5):
        twin.step(np.full(4, 0.3, np.float32))
    for _ in range(5):
        a = np.full(4, -0.2, np.float32)
        np.testing.assert_array_equal(env.step(a)[0], twin.step(a)[0])


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_a_refused_vector_reset_checks_every_row_before_resetting_any(env_id):
    n = 3
    venv = gym.make_vec(env_id, num_envs=n)
    venv.reset(seed=5)
    for _ in range(4):
        venv.step(np.full((n, 4), 0.3, np.float32))
    states = venv.states
    rngs = [r.bit_generator.state for r in venv.unwrapped._rngs]
    rows = np.stack([venv.states[0]] * n)
    rows[2] = _terminal_state(env_id)  # the last row is bad: the first two must not be reset
    with pytest.raises(ValueError, match="env 2"):
        venv.reset(seed=0, options={"state": rows})
    np.testing.assert_array_equal(venv.states, states)
    assert [r.bit_generator.state for r in venv.unwrapped._rngs] == rngs
    with pytest.raises(ValueError, match="shape"):
        venv.reset(options={"state": np.zeros((n + 1, 8))})
    np.testing.assert_array_equal(venv.states, states)


def test_juggle_vector_reset_takes_per_env_ball_rows():
    n = 3
    venv = gym.make_vec("DrubbleJuggle-v0", num_envs=n)
    balls = np.array([[0.0, 0.2, 5.0, 11.0], [1.0, 3.0, 0.0, 2.0], [2.0, 5.0, -1.0, 0.0]])
    venv.reset(seed=0, options={"ball": balls})
    np.testing.assert_array_equal(venv.balls, balls)
    venv.reset(seed=0, options={"ball": balls[1]})  # one row for every env
    np.testing.assert_array_equal(venv.balls, np.stack([balls[1]] * n))
    with pytest.raises(ValueError, match="not both"):
        venv.reset(options={"ball": balls, "throw": (60.0, 12.0)})


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("substeps", [MAX_SUBSTEPS + 1, 10**9])
def test_substeps_has_an_upper_bound(env_id, substeps):
    with pytest.raises(ValueError, match="substeps"):
        gym.make(env_id, substeps=substeps)
    gym.make(env_id, substeps=MAX_SUBSTEPS).reset(seed=0)


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_a_refused_vector_construction_leaves_no_stray_traceback(env_id):
    with no_stray_tracebacks():
        for kwargs in ({"num_envs": 0}, {"num_envs": 2, "foo": 1}, {"num_envs": 2, "dt": -1.0},
                       {"num_envs": 2, "render_mode": "human"}):
            with pytest.raises(ValueError):
                gym.make_vec(env_id, **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_disturbances_are_reproducible_per_seed_and_change_the_run(env_id):
    def run(seed: int, **kwargs) -> np.ndarray:
        env = gym.make(env_id, **kwargs)
        obs = [env.reset(seed=seed)[0]]
        for _ in range(50):
            o, _, terminated, truncated, _ = env.step(np.zeros(4, np.float32))
            obs.append(o)
            if terminated or truncated:
                break
        return np.array(obs)

    noisy = dict(DISTURBED, param_spread=0.0)
    np.testing.assert_array_equal(run(1, **noisy), run(1, **noisy))
    assert not np.array_equal(run(1, **noisy)[:20], run(2, **noisy)[:20])
    assert not np.array_equal(run(1, **noisy)[:20], run(1)[:20])


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_observation_noise_has_the_stated_spread(env_id):
    n, std = 256, 0.05
    partner = still_partner(env_id)  # a reacting partner would make the states differ
    clean = gym.make_vec(env_id, num_envs=n, **partner)
    noisy = gym.make_vec(env_id, num_envs=n, observation_noise_std=std, **partner)
    a, _ = clean.reset(seed=0)
    b, _ = noisy.reset(seed=0)
    zeros = np.zeros((n, 4), np.float32)
    diffs = [b - a]
    for _ in range(20):
        diffs.append(noisy.step(zeros)[0] - clean.step(zeros)[0])
    d = np.concatenate(diffs).ravel()
    assert abs(d.mean()) < 0.01 * std * 10
    assert d.std() == pytest.approx(std, rel=0.05)


def test_pushes_kick_at_the_stated_rate():
    n, rate, dt = 512, 2.0, 0.02
    venv = gym.make_vec("Drubble-v0", num_envs=n, push_rate=rate, push_impulse=30.0)
    venv.reset(seed=0)
    plain = gym.make_vec("Drubble-v0", num_envs=n)
    plain.reset(seed=0)
    zeros = np.zeros((n, 4), np.float32)
    a, *_ = venv.step(zeros)
    b, *_ = plain.step(zeros)
    kicked = np.abs(a[:, 4] - b[:, 4]) > 0.1  # a 30 N s push changes x_dot by ~0.6 m/s
    expected = -np.expm1(-rate * dt)
    assert kicked.mean() == pytest.approx(expected, abs=4 * np.sqrt(expected / n))


def test_import_works_from_a_read_only_install(tmp_path):
    """No writable __pycache__ and no writable user cache: kernels cache in a temp folder."""
    site = tmp_path / "site"
    package = Path(drubble_gym.__file__).parent
    shutil.copytree(package, site / "drubble_gym",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    for folder in [site / "drubble_gym", *(p for p in (site / "drubble_gym").rglob("*")
                                            if p.is_dir())]:
        (folder / "__pycache__").write_text("not a folder: numba cannot cache here")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(PYTHONPATH=str(site), XDG_CACHE_HOME="/proc/no-cache-here",
               HOME="/proc/no-home-here", PYTHONDONTWRITEBYTECODE="1")
    code = ("import sys\n"
            # an editable install's finder would import the repository's copy instead
            "sys.meta_path[:] = [f for f in sys.meta_path\n"
            "                    if not getattr(f, '__module__', '').startswith('__editable__')]\n"
            "import warnings, gymnasium as gym, numpy as np\n"
            "with warnings.catch_warnings(record=True) as caught:\n"
            "    warnings.simplefilter('always')\n"
            "    import drubble_gym\n"
            f"assert drubble_gym.__file__.startswith({str(site)!r}), drubble_gym.__file__\n"
            "assert any('NUMBA_CACHE_DIR' in str(w.message) for w in caught), caught\n"
            "env = gym.make('Drubble-v0'); env.reset(seed=0)\n"
            "print(env.step(np.zeros(4, np.float32))[1])\n")
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=600, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert float(result.stdout.strip().splitlines()[-1]) >= -1.0


# --------------------------------------------------------------------------------------------
# actuators: delay, lag, torque noise
# --------------------------------------------------------------------------------------------
def _applied_inputs(env_id: str, actions: np.ndarray, **kwargs) -> np.ndarray:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    return np.array([env.step(a)[4]["Q"] for a in actions])


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("delay", [1, 3, 5])
def test_a_step_in_the_command_appears_exactly_delay_steps_late(env_id, delay):
    actions = np.zeros((12, 4), np.float32)
    actions[2:, 1] = 0.5  # a step in the leg command at step 2
    q_max = gym.make(env_id).unwrapped.task.params.q_max
    applied = _applied_inputs(env_id, actions, action_delay=delay)
    expected = np.zeros((12, 4))
    expected[2 + delay:, 1] = 0.5 * q_max[1]
    np.testing.assert_allclose(applied, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(_applied_inputs(env_id, actions)[:, 1],
                                  actions[:, 1] * q_max[1])  # no delay: applied at once


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_the_lag_has_the_stated_time_constant(env_id):
    tau = 0.1
    env = gym.make(env_id)
    step_time = env.unwrapped.task.step_time
    q_max = env.unwrapped.task.params.q_max
    actions = np.zeros((40, 4), np.float32)
    actions[:, 3] = 1.0  # a unit step in the wrist command from the first step
    applied = _applied_inputs(env_id, actions, actuator_time_constant=tau)[:, 3] / q_max[3]
    t = step_time * np.arange(1, 41)
    np.testing.assert_allclose(applied, 1.0 - np.exp(-t / tau), rtol=1e-12)
    # 63 % of the step after one time constant
    k = int(round(tau / step_time))
    assert applied[k - 1] == pytest.approx(1.0 - np.exp(-1.0), rel=1e-9)


def test_torque_noise_has_the_stated_spread_and_stays_within_strength():
    n, mul, add = 512, 0.1, 0.02
    venv = gym.make_vec("Drubble-v0", num_envs=n, torque_noise_mul=mul, torque_noise_add=add)
    venv.reset(seed=0)
    q_max = venv.unwrapped.task.params.q_max
    command = np.tile([0.5, 0.0, 0.0, 0.0], (n, 1)).astype(np.float32)
    applied = np.concatenate([venv.step(command)[4]["Q"] for _ in range(4)]) / q_max
    # Qx = 0.5 (1 + mul N1) + add N2, Qy = add N (nothing commanded)
    assert applied[:, 0].std() == pytest.approx(np.hypot(0.5 * mul, add), rel=0.06)
    assert applied[:, 1].std() == pytest.approx(add, rel=0.06)
    assert applied[:, 0].mean() == pytest.approx(0.5, abs=0.005)
    big = gym.make("Drubble-v0", torque_noise_add=5.0)
    big.reset(seed=0)
    for _ in range(20):
        assert np.all(np.abs(big.step(np.ones(4, np.float32))[4]["Q"]) <= q_max)


@pytest.mark.parametrize("bad", [-1, 11, 2.5, True])
def test_action_delay_is_a_whole_number_of_steps(bad):
    with pytest.raises(ValueError, match="action_delay"):
        gym.make("Drubble-v0", action_delay=bad)
