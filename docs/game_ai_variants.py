"""Variants of ``GameAIController`` behind the figures in ``docs/game_ai.md``.

Run from the repository root::

    python docs/game_ai_variants.py grid     # one-at-a-time changes on the throw grid
    python docs/game_ai_variants.py throws   # push level and out speed on the fixed throws
    python docs/game_ai_variants.py leave    # the ball's horizontal speed off the seat

``grid`` plays the throw grid of ``benchmarks/game_ai_grid.py`` (the same
angles and speeds, read from that file) on the easy seat for 30 s of game
time, once with the default controller and once per changed setting; it
prints the mean scored bounces and how many throws were kept up to the end.

``throws`` plays the fixed throws ``reset(seed=s)``, ``s = 0..49``, on the easy
seat for the whole minute (``train.evaluation.benchmark.nominal_rows``) with the
push switched off and with larger horizontal out speeds.

``leave`` prints, for the default controller on the easy throws ``reset(seed=0)``
and ``reset(seed=5)``, the ball's horizontal speed just after each of the first
eight scored bounces (the ball has no drag, so it keeps that speed until the
next contact).
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import drubble_gym  # noqa: E402,F401  (registers the ids)
from drubble_gym.controllers import GameAIController  # noqa: E402

_GRID = runpy.run_path(str(ROOT / "benchmarks" / "game_ai_grid.py"), run_name="game_ai_grid")
ANGLES: np.ndarray = _GRID["ANGLES"]
SPEEDS: np.ndarray = _GRID["SPEEDS"]
DEFAULTS = GameAIController()

# (label, keyword changes) compared on the grid, one setting at a time.
GRID_VARIANTS: list[tuple[str, dict[str, Any]]] = [("defaults", {})]
for _name in ("kx", "dx", "kth", "dth"):
    for _factor in (0.5, 2.0):
        GRID_VARIANTS.append((f"{_name} x{_factor:g}",
                              {_name: _factor * getattr(DEFAULTS, _name)}))
GRID_VARIANTS += [
    ("crouch_time 0.4", {"crouch_time": 0.4}),
    ("crouch_time 0.6", {"crouch_time": 0.6}),
    ("out_speed -1", {"out_speed": -1.0}),
    ("out_speed 3", {"out_speed": 3.0}),
    ("max_tilt 0.3", {"max_tilt": 0.3}),
    ("max_tilt 1.0", {"max_tilt": 1.0}),
    ("tilt game", {"tilt": "game"}),
]

THROW_VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("defaults", {}),
    ("push_level 0", {"push_level": 0.0}),
    ("out_speed 2", {"out_speed": 2.0}),
    ("out_speed 3", {"out_speed": 3.0}),
    ("out_speed 5", {"out_speed": 5.0}),
]


def grid_result(changes: dict[str, Any], difficulty: str = "easy") -> tuple[float, int]:
    """Mean scored bounces over the grid and the number of throws kept up for 30 s."""
    env = gym.make("DrubbleJuggle-v0", difficulty=difficulty, time_limit=30.0,
                   max_episode_steps=10_000)
    bounces, kept = [], 0
    for angle in ANGLES:
        for speed in SPEEDS:
            obs, _ = env.reset(seed=0, options={"throw": (angle, speed)})
            player = GameAIController.from_env(env, **changes)
            player.reset()
            while True:
                obs, _, terminated, truncated, info = env.step(player.act(obs))
                if terminated or truncated:
                    break
            bounces.append(info["bounces"])
            kept += not terminated
    env.close()
    return float(np.mean(bounces)), kept


def run_grid() -> None:
    print(f"{'variant (easy seat, 30 s)':<28}{'mean bounces':>14}{'kept up':>10}")
    for label, changes in GRID_VARIANTS:
        mean, kept = grid_result(changes)
        print(f"{label:<28}{mean:>14.2f}{kept:>7d}/{ANGLES.size * SPEEDS.size}")


def run_throws(seeds: int = 50) -> None:
    from train.evaluation.benchmark import nominal_rows

    controllers = {label: (lambda env, c=changes: GameAIController.from_env(env, **c))
                   for label, changes in THROW_VARIANTS}
    rows = nominal_rows("DrubbleJuggle-v0", controllers, seeds=range(seeds),
                       env_kwargs={"difficulty": "easy"})
    print(f"easy seat, throws reset(seed=0..{seeds - 1}), 60 s of game time")
    print(f"{'variant':<16}{'bounces':>16}{'distance m':>12}{'max height m':>14}"
          f"{'score':>10}{'dropped':>9}")
    for r in rows:
        print(f"{r['controller']:<16}{r['bounces_mean']:>9.2f} ± {r['bounces_std']:<4.2f}"
              f"{r['distance_mean']:>12.1f}{r['max_height_mean']:>14.2f}"
              f"{r['score_mean']:>10.0f}{r['dropped_frac']:>9.2f}")


def leave_speeds(seed: int, bounces: int = 8) -> list[float]:
    """Ball x-velocity at the end of each step with a scored bounce (m/s)."""
    env = gym.make("DrubbleJuggle-v0", difficulty="easy", max_episode_steps=10_000)
    obs, _ = env.reset(seed=seed)
    player = GameAIController.from_env(env)
    player.reset()
    speeds: list[float] = []
    while len(speeds) < bounces:
        obs, _, terminated, truncated, info = env.step(player.act(obs))
        if info["reward_bounce"] > 0:
            speeds.append(float(info["ball"][2]))
        if terminated or truncated:
            break
    env.close()
    return speeds


def run_leave() -> None:
    for seed in (0, 5):
        speeds = ", ".join(f"{v:.2f}" for v in leave_speeds(seed))
        print(f"easy, reset(seed={seed}): ball vx off the seat, bounces 1..8 (m/s): {speeds}")


COMMANDS = {"grid": run_grid, "throws": run_throws, "leave": run_leave}


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in COMMANDS:
        print(__doc__)
        return 2
    COMMANDS[argv[0]]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
