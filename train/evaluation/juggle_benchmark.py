"""Controllers on DrubbleJuggle-v0's fixed throws, as a library function.

The nominal part of ``python -m train benchmark --env DrubbleJuggle-v0``; it runs
``train.evaluation.benchmark``'s episode
loop and its table and CSV writers with the ``DrubbleJuggle-v0`` task profile
(``train/tasks.py``). Every controller plays the same throws:
``reset(seed=s)`` for ``s = 0 .. N-1``, each episode run to its end (the ball
touching the ground, another termination, or the env's ``time_limit`` of game
time: the env's own step limit, so an easy episode gets its whole minute).

Columns per controller (means over the throws unless stated):

* ``bounces_mean``, ``bounces_std``: scored stool bounces (``info["bounces"]``);
* ``distance_mean`` (m), ``max_height_mean`` (m), ``score_mean``: the game's
  HUD figures at the end of the episode (``info``);
* ``length_steps_mean`` (env steps) and ``length_game_s_mean`` (s of game time,
  ``steps × pace × dt``);
* ``return_mean``: the episode return (the bounces, plus shaping if enabled);
* ``dropped_frac``: fraction of episodes that ended with ``ball_dropped``;
* ``episodes``.

``--controller [NAME=]SPEC`` adds any controller (a built-in name or
``package.module:Name``, see ``drubble_gym.benchmark.controllers``). The
scored robustness protocol of this env (observation noise, delay) is
``python -m drubble_gym.benchmark --protocol juggle-v1``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from train.evaluation import benchmark
from train.profiles.registry import JUGGLE

COLUMNS = ["controller", *(c.key for c in JUGGLE.columns)]


def juggle_rows(env_id: str = "DrubbleJuggle-v0",
                controllers: Mapping[str, Any] | None = None,
                seeds: Iterable[int] = range(100),
                env_kwargs: Mapping[str, Any] | None = None,
                progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run each controller on the same fixed throws; one row (``COLUMNS``) per controller.

    ``controllers`` maps a row name to a controller (``act``/``reset``) or to a
    factory ``f(env) -> controller`` called once with the benchmark's env (so a
    controller can read the difficulty from it). ``env_kwargs`` go to
    ``gymnasium.make`` (e.g. ``{"difficulty": "easy"}``).
    """
    rows, _, _ = benchmark.benchmark_rows(env_id, controllers or {}, seeds, None, env_kwargs,
                                          progress)
    return [{k: r[k] for k in COLUMNS} for r in rows]


def format_markdown(rows: list[dict[str, Any]], title: str | None = None) -> str:
    """The rows as a Markdown table (bounces as mean ± std)."""
    return benchmark.markdown_table(rows, JUGGLE.cells, title)


def default_controllers() -> dict[str, Any]:
    """zero, random and the game's computer player with both tilt rules (factories)."""
    return {name: JUGGLE.controllers[name] for name in JUGGLE.default_controllers}
