"""``python -m train.juggle_benchmark``: controllers on DrubbleJuggle-v0's fixed throws.

Every controller plays the same throws: ``reset(seed=s)`` for ``s = 0 .. N-1``
(the env draws the player's perturbation and the throw from the seed), each
episode run to its end (the ball touching the ground, another termination, or
the env's ``time_limit`` of game time: the env is made with
``max_episode_steps`` equal to the task's own step limit, so an easy episode
gets its whole minute rather than the registry's 3000 steps).

Columns per controller (means over the throws unless stated):

* ``bounces_mean``, ``bounces_std``: scored stool bounces (``info["bounces"]``);
* ``distance_mean`` (m), ``max_height_mean`` (m), ``score_mean``: the game's
  HUD figures at the end of the episode (``info``);
* ``length_steps_mean`` (env steps) and ``length_game_s_mean`` (s of game time,
  ``steps × pace × dt``);
* ``return_mean``: the episode return (the bounces, plus shaping if enabled);
* ``dropped_frac``: fraction of episodes that ended with ``ball_dropped``;
* ``episodes``.

Writes ``juggle_benchmark.csv`` and ``juggle_benchmark.md`` into ``--out``::

    python -m train.juggle_benchmark --seeds 100 --difficulty easy --out runs/juggle_benchmark
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

COLUMNS = [
    "controller",
    "bounces_mean",
    "bounces_std",
    "distance_mean",
    "max_height_mean",
    "score_mean",
    "length_steps_mean",
    "length_game_s_mean",
    "return_mean",
    "dropped_frac",
    "episodes",
]


def _make_env(env_id: str, env_kwargs: Mapping[str, Any] | None) -> gym.Env:
    import drubble_gym  # noqa: F401  (registers the env ids)

    kwargs = dict(env_kwargs or {})
    if "max_episode_steps" not in kwargs:
        probe = gym.make(env_id, **kwargs)
        task = getattr(probe.unwrapped, "task", None)
        probe.close()
        if task is not None and hasattr(task, "limit_steps"):
            kwargs["max_episode_steps"] = int(task.limit_steps)
    return gym.make(env_id, **kwargs)


def _resolve(controller: Any, env: gym.Env):
    """A controller, or a factory ``f(env) -> controller`` (e.g. ``GameAIController.from_env``)."""
    if hasattr(controller, "act"):
        return controller
    if callable(controller):
        return controller(env)
    raise TypeError(f"not a controller nor a factory of one: {controller!r}")


def run_throw(env: gym.Env, controller, seed: int) -> dict[str, Any]:
    """One episode from ``reset(seed=seed)``: the end-of-episode figures."""
    obs, _ = env.reset(seed=int(seed))
    controller.reset()
    ret, steps = 0.0, 0
    info: dict[str, Any] = {"bounces": 0, "distance": 0.0, "max_height": 0.0, "score": 0}
    while True:
        obs, reward, terminated, truncated, info = env.step(controller.act(obs))
        ret += float(reward)
        steps += 1
        if terminated or truncated:
            break
    return {"bounces": int(info["bounces"]), "distance": float(info["distance"]),
            "max_height": float(info["max_height"]), "score": int(info["score"]),
            "steps": steps, "return": ret,
            "dropped": info.get("termination") == "ball_dropped"}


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
    if not controllers:
        raise ValueError("give at least one controller")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("give at least one seed")
    env = _make_env(env_id, env_kwargs)
    try:
        task = getattr(env.unwrapped, "task", None)
        game_dt = float(task.game_dt) if task is not None else float(env.unwrapped.dt)
        rows = []
        for name, c in controllers.items():
            ctrl = _resolve(c, env)
            t0 = time.time()
            eps = [run_throw(env, ctrl, s) for s in seeds]

            def mean(key, eps=eps):
                return float(np.mean([e[key] for e in eps]))

            bounces = np.array([e["bounces"] for e in eps], dtype=float)
            rows.append({
                "controller": name,
                "bounces_mean": float(bounces.mean()),
                "bounces_std": float(bounces.std()),
                "distance_mean": mean("distance"),
                "max_height_mean": mean("max_height"),
                "score_mean": mean("score"),
                "length_steps_mean": mean("steps"),
                "length_game_s_mean": mean("steps") * game_dt,
                "return_mean": mean("return"),
                "dropped_frac": mean("dropped"),
                "episodes": len(eps),
            })
            if progress is not None:
                r = rows[-1]
                progress(f"{name:>20s}: bounces {r['bounces_mean']:.2f} ± {r['bounces_std']:.2f}"
                         f"  score {r['score_mean']:.0f}  ({time.time() - t0:.1f} s)")
    finally:
        env.close()
    return rows


def _fmt(v: Any, digits: int = 3) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{digits}g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def format_markdown(rows: list[dict[str, Any]], title: str | None = None) -> str:
    """The rows as a Markdown table (bounces as mean ± std)."""
    head = ["controller", "bounces", "distance (m)", "max height (m)", "score",
            "length (steps)", "length (game s)", "return", "dropped"]
    lines = [f"### {title}", ""] if title else []
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for r in rows:
        cells = [r["controller"], f"{r['bounces_mean']:.2f} ± {r['bounces_std']:.2f}",
                 _fmt(r["distance_mean"]), _fmt(r["max_height_mean"]), _fmt(r["score_mean"]),
                 _fmt(r["length_steps_mean"], 4), _fmt(r["length_game_s_mean"]),
                 _fmt(r["return_mean"]), _fmt(r["dropped_frac"], 2)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in COLUMNS})


def default_controllers() -> dict[str, Any]:
    """zero, random and the game's computer player with both tilt rules."""
    from drubble_gym.controllers import RandomController, ZeroController
    from drubble_gym.controllers.game_ai import GameAIController

    return {
        "zero": ZeroController(),
        "random": RandomController(seed=0),
        "game_ai": lambda env: GameAIController.from_env(env),
        "game_ai_game_tilt": lambda env: GameAIController.from_env(env, tilt="game"),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.juggle_benchmark",
                                description="Controllers on DrubbleJuggle-v0's fixed throws.")
    p.add_argument("--env", default="DrubbleJuggle-v0")
    p.add_argument("--seeds", type=int, default=100, help="throws reset(seed=s), s = 0..N-1")
    p.add_argument("--difficulty", default="hard", choices=["easy", "hard", "silly"])
    p.add_argument("--out", default="runs/juggle_benchmark", help="folder for CSV and Markdown")
    p.add_argument("--policy", metavar="OUT", default=None, help="add the trained run in OUT")
    p.add_argument("--policy-best", action="store_true", help="use OUT/best_model.zip")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("error: --seeds must be at least 1")
    t0 = time.time()
    controllers = default_controllers()
    if args.policy is not None:
        from drubble_gym.controllers import PolicyController

        try:
            controllers["policy"] = PolicyController.from_run(
                args.policy, which="best" if args.policy_best else "final")
        except (FileNotFoundError, ValueError) as exc:
            raise SystemExit(f"error: --policy: {exc}") from exc
    rows = juggle_rows(args.env, controllers, range(args.seeds),
                       {"difficulty": args.difficulty},
                       progress=None if args.quiet else print)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = format_markdown(rows, f"{args.env} ({args.difficulty}), {args.seeds} throws "
                                  f"(seeds 0..{args.seeds - 1})")
    write_csv(rows, out / "juggle_benchmark.csv")
    (out / "juggle_benchmark.md").write_text(table)
    print()
    print(table)
    print(f"wrote {out / 'juggle_benchmark.csv'}, {out / 'juggle_benchmark.md'} "
          f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
