"""Shared test set-up: headless pygame, and the env ids drubble_gym registers."""

from __future__ import annotations

import os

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
