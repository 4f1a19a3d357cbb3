"""The computer players of the two-player envs, with keyword settings.

``computer_for(env_id, settings)`` is the opponent (Volley) or partner (Double) that
training plays against, clones and anchors to, and that the matches measure against;
``parse_settings`` reads the ``name=value,...`` flags that change it.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym

import drubble_gym  # noqa: F401  (registers the env ids)

ENV_ID = "DrubbleVolley-v0"
DOUBLE_ID = "DrubbleDouble-v0"


def parse_settings(text: str) -> dict[str, float]:
    """``"name=value,name=value"`` (the ``--expert-settings`` and ``--player0-settings``
    flags) as a dict of floats; raises ``ValueError`` for an item that is not
    ``name=number``."""
    settings: dict[str, float] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not name.strip() or not math.isfinite(number):
            raise ValueError(f"a computer-player setting must be name=number, got {item!r}")
        settings[name.strip()] = number
    return settings


def computer_for(env_id: str, settings: dict[str, float] | None = None,
                  flag: str = "--expert-settings", env_kwargs: dict | None = None) -> Any:
    """The computer player of ``env_id`` (made with ``env_kwargs``) with keyword
    ``settings`` (e.g. ``{"max_send_speed": 8.5}``); a setting it does not take raises
    ``ValueError`` naming ``flag``."""
    from drubble_gym.controllers.volley_ai import DoubleAIController, VolleyAIController

    kwargs = dict(env_kwargs or {})
    cls, env = ((DoubleAIController, gym.make(DOUBLE_ID, partner="zero", **kwargs))
                if env_id == DOUBLE_ID
                else (VolleyAIController, gym.make(ENV_ID, opponent="zero", **kwargs)))
    try:
        return cls.from_env(env, **(settings or {}))
    except TypeError as err:
        raise ValueError(f"{flag}: {cls.__name__} has no such setting ({err})") from None
