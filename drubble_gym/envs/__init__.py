"""The environments: one per module, each with its native vector env."""

from .drubble import DrubbleEnv, DrubbleVectorEnv

__all__ = ["DrubbleEnv", "DrubbleVectorEnv"]
