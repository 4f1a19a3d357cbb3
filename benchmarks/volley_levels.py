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
The table is in docs/two_player.md; the games are ``drubble_gym.benchmark.games``'.
"""

from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym.benchmark import games
from drubble_gym.benchmark.games import GameResult, elo
from drubble_gym.controllers.volley_ai import VOLLEY_LEVELS, VolleyAIController

LEVELS = tuple(VOLLEY_LEVELS)


def play_game(level0: str, level1: str, seed: int) -> GameResult:
    """One game to the env's ``points_to_win``, ``level0`` on player 0's side."""
    return games.play_game(lambda env: VolleyAIController.from_env(env, level=level0),
                           VolleyAIController(level=level1), seed)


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
