"""Shared test set-up: headless pygame, and the env ids drubble_gym registers."""

from __future__ import annotations

import contextlib
import gc
import os
import sys

# Before pygame is imported anywhere: no window, no sound device, no banner.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
# SB3 models trained without a logger of their own write an empty SB3-<date> folder
# into SB3_LOGDIR, by default the system's temp folder: keep them in one place.
if "SB3_LOGDIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["SB3_LOGDIR"] = tempfile.mkdtemp(prefix="drubble-gym-tests-sb3-")
    atexit.register(shutil.rmtree, os.environ["SB3_LOGDIR"], ignore_errors=True)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import drubble_gym  # noqa: E402, F401  (registers the ids)

#: Every id registered by drubble_gym.
ENV_IDS = sorted(
    env_id for env_id, spec in gym.registry.items()
    if isinstance(spec.entry_point, str) and spec.entry_point.startswith("drubble_gym")
)
#: The ids with a native vector env.
VECTOR_IDS = [env_id for env_id in ENV_IDS if gym.registry[env_id].vector_entry_point]
#: The disturbance keywords every task takes.
DISTURBED = dict(observation_noise_std=0.01, push_rate=2.0, push_impulse=20.0, param_spread=0.2,
                 action_delay=2, actuator_time_constant=0.05, torque_noise_mul=0.05,
                 torque_noise_add=0.01)


def partner_kwargs(env_id: str, name: str) -> dict:
    """The keyword that makes a two-player env's other player the controller ``name``
    (``"zero"``, ``"random"``); nothing for a one-player env."""
    from gymnasium.envs.registration import load_env_creator

    from drubble_gym.shell.partner import PartnerEnv

    cls = load_env_creator(gym.registry[env_id].entry_point)
    if isinstance(cls, type) and issubclass(cls, PartnerEnv):
        return {cls.partner_keyword: name}
    return {}


def still_partner(env_id: str) -> dict:
    """A zero-action other player for a two-player env: what happens then depends on the
    given actions alone, as in a one-player env (the default partner reacts to its own,
    possibly noisy, observation)."""
    return partner_kwargs(env_id, "zero")


def pumping_actions(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Big actions that pump energy into the rates in every third env (so that those
    terminate and reset in the middle of the vector step's lane blocks), random ones
    elsewhere."""
    actions = rng.uniform(-3.0, 3.0, (obs.shape[0], 4))
    sign = np.where(obs[:, 4:8] >= 0.0, 1.0, -1.0)
    pump = 3.0 * np.stack([sign[:, 3], sign[:, 1], sign[:, 2], sign[:, 3]], axis=1)
    third = np.arange(obs.shape[0]) % 3 == 0
    actions[third] = pump[third]
    return actions.astype(np.float32)


def lockstep(envs, reference, seed: int, action_seed: int, steps: int = 100):
    """Reset two vector envs with ``seed`` and step both with the same
    :func:`pumping_actions`, asserting after each step that the observations,
    rewards and flags are equal to the last bit; yields ``(k, done_before, info,
    reference_info)`` per step (``done_before``: the envs of ``envs`` that this
    step resets), for the caller's own checks."""
    obs, _ = envs.reset(seed=seed)
    ref, _ = reference.reset(seed=seed)
    np.testing.assert_array_equal(obs, ref)
    rng = np.random.default_rng(action_seed)
    for k in range(steps):
        actions = pumping_actions(obs, rng)
        done_before = envs.unwrapped._prev_done.copy()
        obs, rewards, terminated, truncated, info = envs.step(actions)
        ref, ref_rewards, ref_terminated, ref_truncated, ref_info = reference.step(actions)
        np.testing.assert_array_equal(obs, ref, err_msg=f"step {k}")
        np.testing.assert_array_equal(rewards, ref_rewards, err_msg=f"step {k}")
        np.testing.assert_array_equal(terminated, ref_terminated, err_msg=f"step {k}")
        np.testing.assert_array_equal(truncated, ref_truncated, err_msg=f"step {k}")
        yield k, done_before, info, ref_info


@contextlib.contextmanager
def no_stray_tracebacks():
    """Fail if the block leaves an exception that Python could only report as
    unraisable (a ``__del__`` of a half-built object raising at collection)."""
    raised = []
    old_hook = sys.unraisablehook
    sys.unraisablehook = raised.append
    try:
        yield
        gc.collect()
    finally:
        sys.unraisablehook = old_hook
    assert raised == [], [str(r.exc_value) for r in raised]
