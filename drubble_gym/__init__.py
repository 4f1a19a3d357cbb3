"""drubble-gym: Gymnasium environments for the game dRuBbLe.

Importing the package registers the environment ids with Gymnasium::

    import gymnasium as gym
    import drubble_gym  # noqa: F401

    env = gym.make("Drubble-v0")
"""

from gymnasium.envs.registration import register, registry

from ._numba_cache import ensure_cache_location

ensure_cache_location()  # before any compiled kernel is defined

from .params import Params  # noqa: E402

__version__ = "0.1.0"
__all__ = ["Params", "__version__"]

# Drubble-v0's reward_threshold: the LQR controller's mean return on the starts
# reset(seed=0..99) (the README's nominal table, python -m train benchmark --no-robustness).
DRUBBLE_V0_REWARD_THRESHOLD = 458.0

# The envs truncate their episodes themselves (each task's ``time_limit``): no
# ``max_episode_steps`` here, so that the episode length has one owner.
if "Drubble-v0" not in registry:
    register(
        id="Drubble-v0",
        entry_point="drubble_gym.envs.drubble:DrubbleEnv",
        vector_entry_point="drubble_gym.envs.drubble:DrubbleVectorEnv",
        reward_threshold=DRUBBLE_V0_REWARD_THRESHOLD,
    )

if "DrubbleJuggle-v0" not in registry:
    register(
        id="DrubbleJuggle-v0",
        entry_point="drubble_gym.envs.juggle:DrubbleJuggleEnv",
        vector_entry_point="drubble_gym.envs.juggle:DrubbleJuggleVectorEnv",
    )

if "DrubbleVolley-v0" not in registry:
    register(
        id="DrubbleVolley-v0",
        entry_point="drubble_gym.envs.volley:DrubbleVolleyEnv",
        vector_entry_point="drubble_gym.envs.volley:DrubbleVolleyVectorEnv",
    )

if "DrubbleDouble-v0" not in registry:
    register(
        id="DrubbleDouble-v0",
        entry_point="drubble_gym.envs.double:DrubbleDoubleEnv",
        vector_entry_point="drubble_gym.envs.double:DrubbleDoubleVectorEnv",
    )
