"""Volley dRuBbLe for PettingZoo: ``parallel_env()`` and its AEC form ``env()``.

Agents ``player_0`` (left of the net) and ``player_1`` (right), each with its
own mirrored view (``DrubbleVolley-v0``'s docstring); rewards +1 to the winner
and −1 to the loser of each point. Keywords are ``DrubbleVolley-v0``'s.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv

from ..envs.volley import DrubbleVolleyEnv
from ._base import TwoPlayerParallelEnv, aec_form

__all__ = ["env", "parallel_env", "raw_env"]


class raw_env(TwoPlayerParallelEnv):  # noqa: N801 - PettingZoo's name for the env class
    """Volley dRuBbLe's two players as a PettingZoo ``ParallelEnv``."""

    env_class = DrubbleVolleyEnv
    metadata = {**TwoPlayerParallelEnv.metadata, "name": "drubble_volley_v0"}


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> raw_env:
    """The ``ParallelEnv``."""
    return raw_env(render_mode=render_mode, **kwargs)


def env(render_mode: str | None = None, **kwargs: Any) -> AECEnv:
    """The AEC form of :func:`parallel_env` (PettingZoo's ``parallel_to_aec``, each agent's
    action checked on its own step)."""
    return aec_form(parallel_env(render_mode=render_mode, **kwargs))
