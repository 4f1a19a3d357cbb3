"""Per-episode figures of the drubble envs, from one :func:`run_episode` result.

``Drubble-v0`` (:func:`seat_figures`): ``success`` is an episode that runs to
its end with the seat within :data:`SUCCESS_RADIUS` of the target at every
step of the last :data:`SUCCESS_WINDOW`. ``DrubbleJuggle-v0``
(:func:`juggle_figures`): ``success`` is an episode that runs to its time
limit with the ball kept up (no termination).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["FIGURES", "SUCCESS_RADIUS", "SUCCESS_WINDOW", "juggle_figures", "seat_figures"]

#: seat within this distance of the target counts as on target (m)
SUCCESS_RADIUS = 0.1
#: a successful episode stays on target for this long at its end (s)
SUCCESS_WINDOW = 2.0


def seat_figures(ep: dict, dt: float, max_steps: int) -> dict:
    """Figures of one ``Drubble-v0`` episode.

    ``success`` (module docstring); ``rms``: RMS seat error (m); ``effort``:
    ``∫‖a‖² dt`` of the normalized action (s); ``maxQ``: the largest physical
    force of each channel; ``settle``: time from which the seat stays within
    ``SUCCESS_RADIUS`` (an episode that never settles, or ends early, counts as
    ``max_steps * dt``); ``length`` in steps; ``return``.
    """
    err = ep["seat_error"]
    n = ep["length"]
    window = int(round(SUCCESS_WINDOW / dt))
    full = not ep["terminated"] and n >= window
    success = bool(full and np.all(err[-window:] <= SUCCESS_RADIUS))
    outside = np.nonzero(err > SUCCESS_RADIUS)[0]
    if ep["terminated"]:
        settle = max_steps * dt
    elif len(outside) == 0:
        settle = 0.0
    elif outside[-1] == n - 1:
        settle = max_steps * dt
    else:
        settle = (outside[-1] + 1) * dt
    q = np.abs(ep["Q"]) if ep["Q"].size else np.full((1, 4), np.nan)
    return {
        "return": ep["return"],
        "success": success,
        "rms": float(np.sqrt(np.mean(err**2))) if len(err) else math.nan,
        "effort": float(np.sum(ep["actions"] ** 2) * dt),
        "maxQ": q.max(axis=0),
        "settle": settle,
        "length": n,
    }


def _seat(ep: dict, task) -> dict:
    f = seat_figures(ep, float(task.dt), int(task.episode_steps))
    del f["maxQ"]
    return f


def juggle_figures(ep: dict, task) -> dict:
    """Figures of one ``DrubbleJuggle-v0`` episode: the game's HUD figures at its
    end (``bounces``, ``distance``, ``max_height``, ``score``), ``game_s`` (game
    time played), ``return``, ``length``, ``success`` and ``dropped``."""
    info = ep["info"]
    return {
        "return": ep["return"],
        "success": not ep["terminated"],
        "bounces": int(info["bounces"]),
        "distance": float(info["distance"]),
        "max_height": float(info["max_height"]),
        "score": int(info["score"]),
        "game_s": ep["length"] * float(task.step_time),
        "dropped": info.get("termination") == "ball_dropped",
        "length": ep["length"],
    }


#: env id -> ``f(episode, task) -> figures``
FIGURES: dict[str, Callable[[dict, object], dict]] = {
    "Drubble-v0": _seat,
    "DrubbleJuggle-v0": juggle_figures,
}
