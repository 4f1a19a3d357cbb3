"""The game's computer player on a grid of throws over the game's whole range.

Run: ``python benchmarks/game_ai_grid.py``. 48 throws (8 angles from 30° to
79° × 6 speeds from 8 to 18 m/s) on DrubbleJuggle-v0, 30 s of game time each,
for both tilt rules and the easy and hard seats; prints the mean scored bounces
and how many throws were kept up to the end. The grid spans the game's whole
throw range, wider than the fixed benchmark throws of
``python -m train benchmark --env DrubbleJuggle-v0``; ``docs/game_ai_variants.py grid`` plays
the same grid with one controller setting changed at a time. The results are
in ``docs/game_ai.md``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym.controllers import GameAIController

ANGLES = np.linspace(30.0, 79.0, 8)  # degrees
SPEEDS = np.linspace(8.0, 18.0, 6)  # m/s


def grid_result(difficulty: str, tilt: str) -> tuple[float, int]:
    env = gym.make("DrubbleJuggle-v0", difficulty=difficulty, time_limit=30.0,
                   max_episode_steps=10_000)
    bounces, kept = [], 0
    for angle in ANGLES:
        for speed in SPEEDS:
            obs, _ = env.reset(seed=0, options={"throw": (angle, speed)})
            player = GameAIController.from_env(env, tilt=tilt)
            player.reset()
            while True:
                obs, _, terminated, truncated, info = env.step(player.act(obs))
                if terminated or truncated:
                    break
            bounces.append(info["bounces"])
            kept += not terminated
    return float(np.mean(bounces)), kept


def main() -> None:
    print(f"{'difficulty':<12}{'tilt':<12}{'mean bounces':>14}{'kept up':>10}")
    for difficulty in ("easy", "hard"):
        for tilt in ("predictive", "game"):
            mean, kept = grid_result(difficulty, tilt)
            print(f"{difficulty:<12}{tilt:<12}{mean:>14.2f}{kept:>7d}/48")


if __name__ == "__main__":
    main()
