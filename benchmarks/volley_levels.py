"""The Volley computer player's levels against each other, in whole games.

Run: ``python benchmarks/volley_levels.py [--games 20] [--seed 8100]``. Every pair
of levels of :class:`~drubble_gym.controllers.volley_ai.VolleyAIController`
(``easy``, ``normal``, ``hard``, each against itself too) plays ``--games``
games to 5 on seeds ``seed, seed + 1, ...`` with the env's defaults
(``gym.make("DrubbleVolley-v0")``), the first level on player 0's side in the
even games and on player 1's in the odd ones. Prints, per pair: games ended
(``game_over`` within the time limit), games won by each level, points per
minute of game time, the mean rally (seconds of game time and seat contacts),
and the share of rallies that were lets; then each level's Elo from all the
games between different levels (maximum likelihood, the mean rating 1000).
The table is in docs/two_player.md.
"""

from __future__ import annotations

import argparse
import itertools
import math
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym.controllers.volley_ai import VOLLEY_LEVELS, VolleyAIController

LEVELS = tuple(VOLLEY_LEVELS)


@dataclass
class GameResult:
    """One game: its score (player 0, player 1), whether it ended, its rallies."""

    score: tuple[int, int]
    ended: bool
    game_time: float  # s
    rally_times: list[float] = field(default_factory=list)  # s, points and lets
    rally_hits: list[int] = field(default_factory=list)
    lets: int = 0


def play_game(level0: str, level1: str, seed: int) -> GameResult:
    """One game to the env's ``points_to_win``, ``level0`` on player 0's side."""
    env = gym.make("DrubbleVolley-v0", opponent=VolleyAIController(level=level1))
    player = VolleyAIController.from_env(env, level=level0)
    obs, _ = env.reset(seed=seed)
    step_time = env.unwrapped.task.step_time
    result = GameResult((0, 0), False, 0.0)
    steps = rally_start = 0
    while True:
        obs, _, terminated, truncated, info = env.step(player.act(obs))
        steps += 1
        if info["let"] or info["point_winner"] >= 0:
            result.rally_times.append((steps - rally_start) * step_time)
            result.rally_hits.append(int(info["rally_hits"]))
            result.lets += bool(info["let"])
            rally_start = steps
        if terminated or truncated:
            result.score = (int(info["score"][0]), int(info["score"][1]))
            result.ended = info.get("termination") == "game_over"
            result.game_time = steps * step_time
            env.close()
            return result


def play_pair(first: str, second: str, games: int, seed: int) -> list[tuple[GameResult, bool]]:
    """``games`` games, sides alternating; each with True where ``first`` is player 0."""
    out = []
    for i in range(games):
        first_left = i % 2 == 0
        left, right = (first, second) if first_left else (second, first)
        out.append((play_game(left, right, seed + i), first_left))
    return out


def wins(results: list[tuple[GameResult, bool]]) -> tuple[int, int]:
    """Games won by the pair's first and second level (a game not ended counts for neither)."""
    first = second = 0
    for r, first_left in results:
        if not r.ended:
            continue
        left_won = r.score[0] > r.score[1]
        if left_won == first_left:
            first += 1
        else:
            second += 1
    return first, second


def elo(records: dict[tuple[str, str], tuple[int, int]], iterations: int = 2000
        ) -> dict[str, float]:
    """Elo ratings (400-point logistic scale, mean 1000) maximising the likelihood of the
    won games ``records[(a, b)] = (wins of a, wins of b)``, by gradient ascent; a level
    that wins or loses every game gets a finite rating by a prior of one draw per pair."""
    names = sorted({n for pair in records for n in pair})
    r = dict.fromkeys(names, 0.0)
    for _ in range(iterations):
        grad = dict.fromkeys(names, 0.0)
        for (a, b), (wa, wb) in records.items():
            wa, wb = wa + 0.5, wb + 0.5
            p = 1.0 / (1.0 + 10.0 ** ((r[b] - r[a]) / 400.0))
            grad[a] += wa - (wa + wb) * p
            grad[b] -= wa - (wa + wb) * p
        for n in names:
            r[n] += 2.0 * grad[n]
        mean = sum(r.values()) / len(r)
        r = {n: v - mean for n, v in r.items()}
    return {n: 1000.0 + v for n, v in r.items()}


def pair_row(first: str, second: str, results: list[tuple[GameResult, bool]]) -> str:
    games = [r for r, _ in results]
    ended = sum(r.ended for r in games)
    w1, w2 = wins(results)
    points = sum(sum(r.score) for r in games)
    minutes = sum(r.game_time for r in games) / 60.0
    rallies = [t for r in games for t in r.rally_times]
    hits = [h for r in games for h in r.rally_hits]
    lets = sum(r.lets for r in games)
    return (f"| {first} – {second} | {ended}/{len(games)} | {w1} : {w2} | "
            f"{points / minutes:.2f} | {np.mean(rallies):.1f} | {np.mean(hits):.1f} | "
            f"{100.0 * lets / max(1, len(rallies)):.1f} % |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", type=int, default=20)
    parser.add_argument("--seed", type=int, default=8100)
    args = parser.parse_args(argv)
    print("| levels | games ended | games won | points per minute | rally (s) | "
          "rally (contacts) | lets |")
    print("|---|---|---|---|---|---|---|")
    records = {}
    for first, second in itertools.combinations_with_replacement(LEVELS, 2):
        results = play_pair(first, second, args.games, args.seed)
        print(pair_row(first, second, results), flush=True)
        if first != second:
            records[(first, second)] = wins(results)
    print()
    print("| level | Elo |")
    print("|---|---|")
    for name, rating in sorted(elo(records).items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {rating:.0f} |" if math.isfinite(rating) else f"| {name} | – |")


if __name__ == "__main__":
    main()
