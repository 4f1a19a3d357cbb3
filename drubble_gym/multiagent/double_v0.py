"""Double dRuBbLe for PettingZoo: ``parallel_env()`` and its AEC form ``env()``.

Agents ``player_0`` and ``player_1``, taking turns with the ball on one side,
each with its own view (``DrubbleDouble-v0``'s docstring); both get +1 for
each scored bounce. Keywords are ``DrubbleDouble-v0``'s.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv

from ..envs.double import DrubbleDoubleEnv
from ._base import TwoPlayerParallelEnv, aec_form

__all__ = ["env", "parallel_env", "raw_env"]


class raw_env(TwoPlayerParallelEnv):  # noqa: N801 - PettingZoo's name for the env class
    """Double dRuBbLe's two players as a PettingZoo ``ParallelEnv``."""

    env_class = DrubbleDoubleEnv
    metadata = {**TwoPlayerParallelEnv.metadata, "name": "drubble_double_v0"}


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> raw_env:
    """The ``ParallelEnv``."""
    return raw_env(render_mode=render_mode, **kwargs)


def env(render_mode: str | None = None, **kwargs: Any) -> AECEnv:
    """The AEC form of :func:`parallel_env` (PettingZoo's ``parallel_to_aec``, each agent's
    action checked on its own step)."""
    return aec_form(parallel_env(render_mode=render_mode, **kwargs))
