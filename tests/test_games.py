"""Whole games of Volley (drubble_gym.benchmark.games) and the run's games benchmark."""

from __future__ import annotations

import math

import pytest

from drubble_gym.benchmark.games import match, play_game
from drubble_gym.controllers.volley_ai import VolleyAIController


def _level(level):
    return lambda env: VolleyAIController.from_env(env, level=level)


def test_a_game_ends_at_five_and_replays_from_its_seed():
    a = play_game(_level("normal"), VolleyAIController(level="normal"), seed=3, server=1)
    b = play_game(_level("normal"), VolleyAIController(level="normal"), seed=3, server=1)
    assert a == b and a.ended and max(a.score) == 5 and a.winner == (a.score[1] == 5)
    assert len(a.rally_times) == sum(a.score) + a.lets


def test_a_match_counts_whole_games():
    res = match(_level("hard"), VolleyAIController(level="easy"), games=4, first_seed=8200)
    assert res["won"] + res["lost"] + res["unfinished"] == 4
    assert res["won"] > res["lost"] and res["point_diff"] > 0
    assert math.isfinite(res["point_diff_ci95"]) and 0.0 <= res["lets_share"] < 0.1
    with pytest.raises(ValueError, match="games must be a whole number"):
        match(_level("hard"), "zero", games=0)
