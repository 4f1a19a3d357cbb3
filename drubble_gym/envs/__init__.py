"""The environments: one per module, each with its native vector env."""

from .drubble import DrubbleEnv, DrubbleVectorEnv

__all__ = ["DrubbleEnv", "DrubbleVectorEnv"]
from .juggle import DrubbleJuggleEnv, DrubbleJuggleVectorEnv  # noqa: E402

__all__ += ["DrubbleJuggleEnv", "DrubbleJuggleVectorEnv"]
