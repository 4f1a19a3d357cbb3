"""``python -m train.juggle_benchmark``: controllers on DrubbleJuggle-v0's fixed throws.

The nominal part of ``python -m train.benchmark --env DrubbleJuggle-v0`` as a
library function and a short command; both run ``train.benchmark``'s episode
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

Writes ``juggle_benchmark.csv`` and ``juggle_benchmark.md`` into ``--out``::

    python -m train.juggle_benchmark --seeds 100 --difficulty easy --out runs/juggle_benchmark
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from drubble_gym.benchmark.cli import split_name

from . import benchmark
from .tasks import JUGGLE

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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.juggle_benchmark",
                                description="Controllers on DrubbleJuggle-v0's fixed throws.")
    p.add_argument("--env", default="DrubbleJuggle-v0")
    p.add_argument("--seeds", type=int, default=100, help="throws reset(seed=s), s = 0..N-1")
    p.add_argument("--difficulty", default="hard", choices=["easy", "hard", "silly"])
    p.add_argument("--out", default="runs/juggle_benchmark", help="folder for CSV and Markdown")
    p.add_argument("--policy", metavar="OUT", default=None, help="add the trained run in OUT")
    p.add_argument("--policy-best", action="store_true", help="use OUT/best_model.zip")
    p.add_argument("--controller", action="append", default=[], metavar="[NAME=]SPEC",
                   help="add a controller: a built-in name or package.module:Name (a class, "
                        "a factory f(env) or a callable obs -> action); repeatable")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("error: --seeds must be at least 1")
    if not args.out.strip():
        raise SystemExit("error: --out must not be empty")
    t0 = time.time()
    controllers = default_controllers()
    if args.policy is not None:
        try:
            factory, _, _ = benchmark.policy_factory(
                args.policy, "best" if args.policy_best else "final")
        except (FileNotFoundError, ValueError) as exc:
            raise SystemExit(f"error: --policy: {exc}") from exc
        controllers["policy"] = factory
    for text in args.controller:
        name, spec = split_name(text)
        controllers[name or spec.split(":")[-1].split(".")[-1]] = spec
    try:
        rows = juggle_rows(args.env, controllers, range(args.seeds),
                           {"difficulty": args.difficulty},
                           progress=None if args.quiet else print)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = format_markdown(rows, f"{args.env} ({args.difficulty}), {args.seeds} throws "
                                  f"(seeds 0..{args.seeds - 1})")
    benchmark.write_csv(rows, COLUMNS, out / "juggle_benchmark.csv")
    (out / "juggle_benchmark.md").write_text(table)
    print()
    print(table)
    print(f"wrote {out / 'juggle_benchmark.csv'}, {out / 'juggle_benchmark.md'} "
          f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
