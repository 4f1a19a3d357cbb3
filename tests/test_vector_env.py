"""Tests of the native vector environments (``vector_entry_point``) registered by drubble_gym."""

from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np
import pytest
from conftest import DISTURBED, VECTOR_IDS
from gymnasium.envs.registration import load_env_creator
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

STOOL_VECTOR_IDS = [env_id for env_id in VECTOR_IDS if gym.registry[env_id].vector_entry_point
                    == "drubble_gym.envs.drubble:DrubbleVectorEnv"]

#: The ids whose observation starts with the player's own 8-state and whose episodes big
#: random actions do not end within the short horizon: the stool envs, and Volley, where a
#: lost point is not an episode end (a game is five points). Their even-numbered envs pump.
PUMPED_IDS = STOOL_VECTOR_IDS + [env_id for env_id in VECTOR_IDS if env_id.startswith(
    "DrubbleVolley")]

KWARG_SETS = [pytest.param({}, id="nominal"), pytest.param(DISTURBED, id="disturbed")]
STOOL_INFO_KEYS = ("reward_tracking", "reward_effort", "seat_error", "seat_position", "Q")


def test_drubble_v0_has_a_native_vector_env():
    assert "Drubble-v0" in STOOL_VECTOR_IDS


def _info_keys(env_id: str) -> tuple[str, ...]:
    """The info keys of a running (not terminated) single env's step."""
    env = gym.make(env_id)
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert not terminated
    keys = tuple(sorted(set(info) - {"termination"}))
    if env_id in STOOL_VECTOR_IDS:
        assert set(STOOL_INFO_KEYS) <= set(keys)
    return keys


def _termination_reasons(env_id: str) -> set:
    """Every reason named in the env module's ``*TERMINATION_REASONS`` tuples, None excluded."""
    module = importlib.import_module(gym.registry[env_id].entry_point.split(":")[0])
    return {reason for name in dir(module) if name.endswith("TERMINATION_REASONS")
            for reason in getattr(module, name)} - {None}


def _short_horizon(env_id: str) -> int:
    """A horizon at which, under _pumping_actions, some episodes terminate and some truncate."""
    return 60 if env_id in STOOL_VECTOR_IDS else 110


def _make_vec(env_id: str, num_envs: int, **kwargs) -> gym.vector.VectorEnv:
    return gym.make_vec(env_id, num_envs=num_envs, **kwargs)


def _pumping_actions(obs: np.ndarray, rng: np.random.Generator,
                     shape: tuple[int, ...], env_id: str) -> np.ndarray:
    """Big random actions; for the :data:`PUMPED_IDS`, the even-numbered envs pump energy
    into the rates (forces along the rates, observations 4–7), so that they terminate while
    the odd ones truncate.

    For any other env they are plain big random numbers, out of range so that clipping is
    exercised too.
    """
    n, m = shape
    actions = rng.uniform(-3.0, 3.0, shape)
    if env_id in PUMPED_IDS and m == 4:
        sign = np.where(obs[:, 4:] >= 0.0, 1.0, -1.0)
        pump = np.stack([sign[:, 3], sign[:, 1], sign[:, 2], sign[:, 3]], axis=1)
        pump *= rng.uniform(0.5, 3.0, shape)
        even = np.arange(n) % 2 == 0
        actions[even] = pump[even]
    return actions.astype(np.float32)


# --------------------------------------------------------------------------------------------
# construction
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_make_vec_returns_the_native_vector_env(env_id):
    spec = gym.registry[env_id]
    native_cls = load_env_creator(spec.vector_entry_point)
    single = gym.make(env_id)
    for n in (1, 3):
        venv = gym.make_vec(env_id, num_envs=n)
        assert type(venv) is native_cls
        assert venv.num_envs == n
        assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
        assert venv.single_observation_space == single.observation_space
        assert venv.single_action_space == single.action_space
        assert venv.observation_space == batch_space(single.observation_space, n)
        assert venv.action_space == batch_space(single.action_space, n)
        assert venv.max_episode_steps == single.unwrapped.task.episode_steps
        obs, info = venv.reset(seed=0)
        assert venv.observation_space.contains(obs)
        assert isinstance(info, dict)
        venv.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(num_envs=0), "num_envs"),
        (dict(num_envs=2, max_episode_steps=0), "max_episode_steps"),
        (dict(num_envs=2, foo=1), "foo"),
        (dict(num_envs=2, mp=-1.0), "mp"),
        (dict(num_envs=2, dt=0.0), "dt"),
        (dict(num_envs=2, substeps=0), "substeps"),
        (dict(num_envs=2, render_mode="human"), "render_mode"),
    ],
    ids=repr,
)
@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_bad_kwargs_raise(env_id, kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make_vec(env_id, **kwargs)


# --------------------------------------------------------------------------------------------
# native == SyncVectorEnv
# --------------------------------------------------------------------------------------------
def _compare_with_sync(env_id: str, kwargs: dict, n: int = 8) -> dict:
    horizon = _short_horizon(env_id)
    steps = 5 * horizon
    native = _make_vec(env_id, n, max_episode_steps=horizon, **kwargs)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        max_episode_steps=horizon, **kwargs)
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    assert native.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"]
    obs, _ = native.reset(seed=123)
    ref, _ = sync.reset(seed=123)
    np.testing.assert_array_equal(obs, ref)
    rng = np.random.default_rng(0)
    info_keys = _info_keys(env_id)
    counts = dict(terminated=0, truncated=0, autoresets=0)
    steps_since_reset = np.zeros(n, dtype=int)
    prev_done = np.zeros(n, dtype=bool)
    for k in range(steps):
        actions = _pumping_actions(obs, rng, native.action_space.shape, env_id)
        obs, rewards, terminated, truncated, info = native.step(actions)
        ref, ref_rewards, ref_terminated, ref_truncated, ref_info = sync.step(actions)
        msg = f"step {k}"
        np.testing.assert_array_equal(obs, ref, err_msg=msg)
        assert obs.dtype == ref.dtype
        np.testing.assert_array_equal(rewards, ref_rewards, err_msg=msg)
        np.testing.assert_array_equal(terminated, ref_terminated, err_msg=msg)
        np.testing.assert_array_equal(truncated, ref_truncated, err_msg=msg)
        assert native.observation_space.contains(obs)
        # Infos agree wherever they are present.
        for key in info_keys:
            mask = info[f"_{key}"]
            if key not in ref_info:  # every sync env was resetting: its info is empty
                assert prev_done.all() and not mask.any(), (msg, key)
                continue
            np.testing.assert_array_equal(mask, ref_info[f"_{key}"], err_msg=key)
            np.testing.assert_array_equal(info[key][mask], ref_info[key][mask], err_msg=key)
        assert ("termination" in info) == ("termination" in ref_info) == terminated.any()
        if terminated.any():
            np.testing.assert_array_equal(info["_termination"], ref_info["_termination"])
            assert list(info["termination"][terminated]) == \
                list(ref_info["termination"][terminated])
        # Next-step autoreset: the step after an episode ends resets that env.
        np.testing.assert_array_equal(rewards[prev_done], 0.0)
        assert not terminated[prev_done].any() and not truncated[prev_done].any()
        counts["autoresets"] += int(prev_done.sum())
        steps_since_reset = np.where(prev_done, 0, steps_since_reset + 1)
        # Truncation happens exactly at the horizon, and only there.
        np.testing.assert_array_equal(truncated, steps_since_reset >= horizon, err_msg=msg)
        counts["terminated"] += int(terminated.sum())
        counts["truncated"] += int(truncated.sum())
        prev_done = terminated | truncated
    native.close()
    sync.close()
    return counts


@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_native_matches_sync_vector_env(env_id, kwargs):
    counts = _compare_with_sync(env_id, kwargs)
    assert counts["terminated"] >= 5, counts
    assert counts["truncated"] >= 1, counts
    assert counts["autoresets"] >= 6, counts


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_native_matches_sync_with_the_registered_horizon(env_id):
    """Zero actions, registered horizon: truncation exactly there (every env, for Drubble-v0)."""
    n = 3
    native = gym.make_vec(env_id, num_envs=n)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    np.testing.assert_array_equal(native.reset(seed=1)[0], sync.reset(seed=1)[0])
    zeros = np.zeros(native.action_space.shape, dtype=np.float32)
    horizon = native.max_episode_steps  # the task's own episode length
    since_reset = np.zeros(n, dtype=int)
    prev_done = np.zeros(n, dtype=bool)
    for _ in range(horizon):
        obs, rewards, terminated, truncated, _ = native.step(zeros)
        ref, ref_rewards, ref_terminated, ref_truncated, _ = sync.step(zeros)
        np.testing.assert_array_equal(obs, ref)
        np.testing.assert_array_equal(rewards, ref_rewards)
        np.testing.assert_array_equal(terminated, ref_terminated)
        np.testing.assert_array_equal(truncated, ref_truncated)
        since_reset = np.where(prev_done, 0, since_reset + 1)
        np.testing.assert_array_equal(truncated, since_reset >= horizon)
        prev_done = terminated | truncated
    if env_id in STOOL_VECTOR_IDS:  # the zero action never drops the stool
        assert truncated.all() and not terminated.any()
        assert since_reset.tolist() == [horizon] * n
    # The step after: everything that ended is reset, reward 0, no flags.
    obs, rewards, terminated, truncated, _ = native.step(zeros)
    ref, *_ = sync.step(zeros)
    np.testing.assert_array_equal(obs, ref)
    np.testing.assert_array_equal(rewards[prev_done], 0.0)
    assert not (terminated | truncated)[prev_done].any()
    native.close()
    sync.close()


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_seed_lists_and_unseeded_resets_match_sync(env_id):
    n = 3
    native = gym.make_vec(env_id, num_envs=n)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    seeds = [5, 17, 2]
    np.testing.assert_array_equal(native.reset(seed=seeds)[0], sync.reset(seed=seeds)[0])
    np.testing.assert_array_equal(native.reset()[0], sync.reset()[0])
    first, _ = native.reset(seed=0)
    assert len({row.tobytes() for row in first}) == n  # sub-envs start differently
    with pytest.raises(ValueError, match="seed"):
        native.reset(seed=[1, 2])


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", KWARG_SETS)
@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_bad_actions_raise_and_leave_env_usable(env_id, kwargs):
    n = 4
    venv = _make_vec(env_id, n, **kwargs)
    twin = _make_vec(env_id, n, **kwargs)
    venv.reset(seed=3)
    twin.reset(seed=3)
    venv.action_space.seed(4)
    actions = [venv.action_space.sample() for _ in range(20)]
    for a in actions[:5]:
        venv.step(a)
        twin.step(a)
    n_env, m = venv.action_space.shape
    nan = np.zeros((n_env, m), dtype=np.float32)
    nan[2, 1] = np.nan
    inf = np.zeros((n_env, m))
    inf[0, 0] = np.inf
    bad = [
        (np.zeros((n_env, m + 1)), "shape"),
        (np.zeros((n_env - 1, m)), "shape"),
        (np.zeros((n_env + 1, m)), "shape"),
        (np.zeros(m), "shape"),
        (np.zeros((n_env * m,)), "shape"),
        (nan, r"finite.*\[2\]"),
        (inf, r"finite.*\[0\]"),
        (np.full((n_env, m), -np.inf), "finite"),
    ]
    for action, match in bad:
        states = venv.unwrapped.states
        with pytest.raises(ValueError, match=match):
            venv.step(action)
        np.testing.assert_array_equal(venv.unwrapped.states, states)
    for a in actions[5:]:
        got, want = venv.step(a), twin.step(a)
        for x, y in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(x, y)
    venv.close()
    twin.close()


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_results_are_not_aliased_to_internal_buffers(env_id):
    venv = gym.make_vec(env_id, num_envs=3)
    obs0, _ = venv.reset(seed=0)
    kept0 = obs0.copy()
    high = np.broadcast_to(venv.single_action_space.high, venv.action_space.shape)
    first = venv.step(high)
    kept = [np.copy(x) for x in first[:4]]
    kept_info = {k: np.copy(v) for k, v in first[4].items()}
    venv.step(-high)
    np.testing.assert_array_equal(obs0, kept0)
    for got, want in zip(first[:4], kept):
        np.testing.assert_array_equal(got, want)
    for key, value in kept_info.items():
        np.testing.assert_array_equal(first[4][key], value, err_msg=key)


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_step_before_reset_raises(env_id):
    venv = gym.make_vec(env_id, num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros(venv.action_space.shape, dtype=np.float32))


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_info_arrays_masks_and_termination_reasons(env_id):
    n = 6
    venv = gym.make_vec(env_id, num_envs=n, max_episode_steps=_short_horizon(env_id))
    info_keys = _info_keys(env_id)
    reasons = _termination_reasons(env_id)
    obs, _ = venv.reset(seed=7)
    rng = np.random.default_rng(1)
    prev_done = np.zeros(n, dtype=bool)
    seen_reasons: set[str] = set()
    seen_reset_masks = False
    for _ in range(4 * _short_horizon(env_id)):
        obs, rewards, terminated, truncated, info = venv.step(
            _pumping_actions(obs, rng, venv.action_space.shape, env_id))
        running = ~prev_done
        for key in info_keys:
            assert key in info and f"_{key}" in info, key
            assert info[key].shape[0] == n
            assert info[f"_{key}"].dtype == bool
            np.testing.assert_array_equal(info[f"_{key}"], running, err_msg=key)
        if env_id in STOOL_VECTOR_IDS:
            assert info["seat_position"].shape == (n, 2)
            assert info["Q"].shape == (n, 4)
            np.testing.assert_array_equal(
                rewards[running],
                (info["reward_tracking"] + info["reward_effort"])[running])
        seen_reset_masks |= bool(prev_done.any())
        if terminated.any():
            assert info["termination"].dtype == object
            np.testing.assert_array_equal(info["_termination"], terminated)
            for i in range(n):
                if terminated[i]:
                    assert info["termination"][i] in reasons
                    seen_reasons.add(info["termination"][i])
                else:
                    assert info["termination"][i] is None
        else:
            assert "termination" not in info and "_termination" not in info
        prev_done = terminated | truncated
    assert seen_reasons, "no env terminated"
    assert seen_reset_masks


@pytest.mark.parametrize("env_id", STOOL_VECTOR_IDS)
def test_reset_to_given_states(env_id):
    n = 3
    venv = gym.make_vec(env_id, num_envs=n)
    single = gym.make(env_id)
    start = single.reset(seed=0)[0].astype(np.float64)
    obs, _ = venv.reset(options={"state": start})  # one state for all envs
    np.testing.assert_array_equal(obs, np.tile(start.astype(np.float32), (n, 1)))
    starts = np.stack([start + 0.01 * i for i in range(n)])
    obs, _ = venv.reset(options={"state": starts})
    np.testing.assert_array_equal(obs, starts.astype(np.float32))
    np.testing.assert_array_equal(venv.unwrapped.states, starts)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    ref, _ = sync.reset(seed=0, options={"state": start})
    np.testing.assert_array_equal(venv.reset(seed=0, options={"state": start})[0], ref)
    zeros = np.zeros(venv.action_space.shape, dtype=np.float32)
    np.testing.assert_array_equal(venv.step(zeros)[0], sync.step(zeros)[0])
    with pytest.raises(ValueError, match="shape"):
        venv.reset(options={"state": starts[:2]})
    bad = starts.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        venv.reset(options={"state": bad})


@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_render_rgb_array_frames(env_id):
    pytest.importorskip("pygame")
    venv = gym.make_vec(env_id, num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2
    for frame in frames:
        assert frame.shape == (450, 800, 3) and frame.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])  # different starts, different pictures
    venv.close()


# --------------------------------------------------------------------------------------------
# Known bug (see the report): reset(options={"reset_mask": mask}) resets every env.
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", VECTOR_IDS)
def test_reset_mask_resets_only_the_masked_envs_like_sync(env_id):
    n = 3
    native = gym.make_vec(env_id, num_envs=n)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
    before, _ = native.reset(seed=1)
    np.testing.assert_array_equal(before, sync.reset(seed=1)[0])
    mask = np.array([True, False, False])
    after_sync, _ = sync.reset(options={"reset_mask": mask})
    after, _ = native.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(after_sync[~mask], before[~mask])  # the reference behaviour
    np.testing.assert_array_equal(after[~mask], before[~mask],
                                  err_msg="unmasked envs were reset")
    np.testing.assert_array_equal(after, after_sync)
