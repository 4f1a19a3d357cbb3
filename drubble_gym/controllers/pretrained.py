"""The shipped agents: each registered env's default-entry policy, inside the package.

``drubble_gym/agents/<env id>.npz`` is the portable policy
(:mod:`drubble_gym.controllers.portable`) that the env's default entry
``python -m train --env ID`` trained; ``<env id>.json`` beside it records how it
was made (written by ``python -m train ship RUN``):

* ``command``, ``commit``, ``date``: the training command, the commit it ran at, when;
* ``run_file``: which of the run's policies it is (``policy.npz`` or ``best_policy.npz``);
* ``metrics``: the entry's benchmark figures, the headline first;
* ``check``: ``{"env_kwargs", "seeds", "returns"}``, the episode returns the policy
  gets from ``reset(seed=s)`` of ``gymnasium.make(env_id, **env_kwargs)`` through the
  benchmark's episode loop; :func:`check_returns` plays them again.

``pretrained(env_id)`` loads the agent (numpy only); the controller name ``agent``
(``--controller agent``, ``opponent="agent"``, ``partner="agent"``) is it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .portable import PortablePolicy

__all__ = ["AGENTS_DIR", "agent_record", "pretrained", "shipped_env_ids"]

#: where the shipped agents' files are
AGENTS_DIR = Path(__file__).resolve().parents[1] / "agents"


def shipped_env_ids() -> tuple[str, ...]:
    """The env ids with a shipped agent (a ``.npz`` and its ``.json``), sorted."""
    return tuple(sorted(p.stem for p in AGENTS_DIR.glob("*.npz")
                        if p.with_suffix(".json").is_file()))


def _path(env_id: str, suffix: str) -> Path:
    if not isinstance(env_id, str) or env_id not in shipped_env_ids():
        raise ValueError(f"no shipped agent for {env_id!r}; there are agents for "
                         f"{list(shipped_env_ids())}")
    return AGENTS_DIR / f"{env_id}{suffix}"


def agent_record(env_id: str) -> dict[str, Any]:
    """The record of ``env_id``'s shipped agent (module docstring); ``ValueError`` for an
    env without one."""
    return json.loads(_path(env_id, ".json").read_text())


def pretrained(env_id: str) -> PortablePolicy:
    """``env_id``'s shipped agent as a controller; ``ValueError`` for an env without one."""
    return PortablePolicy.load(_path(env_id, ".npz"))
