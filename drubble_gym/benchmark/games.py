"""Whole games of Volley dRuBbLe: the two-player mode's measure, as its players count.

A game is ``gym.make("DrubbleVolley-v0", opponent=...)`` with the env's defaults
(first to 5, its let and time limits) played from ``reset(seed)`` to its end: a
side reaching the points to win (``game_over``) or the time limit (unfinished).
:func:`match` plays ``games`` such games on fixed seeds, the first server
alternating, and reports what a player of the game counts: games won, lost and
unfinished, and the mean point difference per game with its 95 % interval (the
measure of slimevolleygym's published scores); the lets, the game time and the
share of decided points are extra figures. :func:`elo` rates players from the
games they won against each other; :func:`games_table` is the Markdown table of
matches.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from .controllers import build_controller
from .runner import run_episode

__all__ = ["GameResult", "elo", "games_table", "match", "play_game"]

ENV_ID = "DrubbleVolley-v0"


@dataclass
class GameResult:
    """One game: its score (player 0, player 1), whether it ended by a side reaching the
    points to win, its game time and its rallies (points and lets)."""

    score: tuple[int, int]
    ended: bool
    game_time: float  # s
    rally_times: list[float] = field(default_factory=list)  # s, points and lets
    rally_hits: list[int] = field(default_factory=list)
    lets: int = 0

    @property
    def winner(self) -> int | None:
        """0 or 1 for a game that ended, None for one cut by the time limit."""
        return (0 if self.score[0] > self.score[1] else 1) if self.ended else None


def play_game(player: Any, opponent: Any, seed: int, server: int | None = None,
              env_kwargs: Mapping[str, Any] | None = None) -> GameResult:
    """One game from ``reset(seed=seed)``: ``player`` on player 0's side (anything
    ``build_controller`` takes, built for the env), ``opponent`` as ``opponent=`` takes
    it; ``server`` (0 or 1) serves first when given."""
    env = gym.make(ENV_ID, opponent=opponent, **dict(env_kwargs or {}))
    try:
        controller = build_controller(player, env)
        options = None if server is None else {"server": [server]}
        tally = _GameTally(env.unwrapped.task.step_time)
        ep = run_episode(env, controller, seed=int(seed), options=options, name="player 0",
                         where="Volley game", observe=tally.observe)
        info = ep["info"]
        result = tally.result
        result.score = (int(info["score"][0]), int(info["score"][1]))
        result.ended = info.get("termination") == "game_over"
        result.game_time = ep["length"] * tally.step_time
        return result
    finally:
        env.close()


class _GameTally:
    """The rallies of one game (:class:`GameResult`'s ``rally_times``, ``rally_hits`` and
    ``lets``), as :func:`run_episode`'s ``observe`` hook."""

    def __init__(self, step_time: float) -> None:
        self.step_time = step_time
        self.result = GameResult((0, 0), False, 0.0)
        self.steps = self.rally_start = 0

    def observe(self, obs: np.ndarray, reward: float, terminated: bool, truncated: bool,
                info: dict[str, Any]) -> None:
        self.steps += 1
        if info["let"] or info["point_winner"] >= 0:
            self.result.rally_times.append((self.steps - self.rally_start) * self.step_time)
            self.result.rally_hits.append(int(info["rally_hits"]))
            self.result.lets += bool(info["let"])
            self.rally_start = self.steps


def match(player: Any, opponent: Any, games: int, first_seed: int = 0,
          env_kwargs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``games`` games on seeds ``first_seed ..``, the first server alternating (player 0
    in the even games): games won, lost and unfinished by ``player``, its mean point
    difference per game with the half-width of its 95 % interval, the lets' share of the
    rallies, the mean game time (s) and, as an extra, the share of decided points won."""
    if not (isinstance(games, int) and games >= 1):
        raise ValueError(f"games must be a whole number >= 1, got {games!r}")
    results = [play_game(player, opponent, first_seed + k, k % 2, env_kwargs)
               for k in range(games)]
    diffs = np.array([r.score[0] - r.score[1] for r in results], dtype=float)
    rallies = sum(len(r.rally_times) for r in results)
    points = [sum(r.score) for r in results]
    won_points = sum(r.score[0] for r in results)
    ci = 1.96 * float(np.std(diffs, ddof=1)) / math.sqrt(games) if games > 1 else math.nan
    return {"games": games, "first_seed": first_seed,
            "won": sum(r.winner == 0 for r in results),
            "lost": sum(r.winner == 1 for r in results),
            "unfinished": sum(r.winner is None for r in results),
            "point_diff": float(np.mean(diffs)), "point_diff_ci95": ci,
            "lets_share": sum(r.lets for r in results) / max(1, rallies),
            "game_time_s": float(np.mean([r.game_time for r in results])),
            "decided_points_share": won_points / max(1, sum(points))}


def elo(records: Mapping[tuple[str, str], tuple[int, int]], iterations: int = 2000
        ) -> dict[str, float]:
    """Elo ratings (400-point logistic scale, mean 1000) maximising the likelihood of the
    won games ``records[(a, b)] = (wins of a, wins of b)``, by gradient ascent; a player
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


def games_table(rows: Mapping[str, Mapping[str, Any]], games: int, first_seed: int) -> list[str]:
    """The Markdown lines of the whole-game table: a caption, then one row per opponent
    of ``rows`` (name -> :func:`match`'s figures as a dict) of ``games`` games each on
    the seeds from ``first_seed``."""
    lines = [f"Whole games to 5 (env defaults), {games} a row on seeds {first_seed}.."
             f"{first_seed + games - 1}, the first server alternating", "",
             "| opponent | games won | lost | unfinished | point difference (mean ± 95 %) "
             "| lets | game time (s) | points won (extra) |", "|---|---|---|---|---|---|---|---|"]
    return lines + [_games_row(name, r) for name, r in rows.items()]


def _games_row(name: str, r: Mapping[str, Any]) -> str:
    return (f"| {name} | {r['won']} / {r['games']} | {r['lost']} | {r['unfinished']} | "
            f"{r['point_diff']:+.2f} ± {r['point_diff_ci95']:.2f} | "
            f"{100 * r['lets_share']:.1f} % | {r['game_time_s']:.0f} | "
            f"{100 * r['decided_points_share']:.0f} % |")
