"""The Volley computer player's levels and aiming, and whole computer-against-computer games."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401
from drubble_gym.controllers.volley_ai import (
    DEFAULT_LEVEL,
    VOLLEY_LEVELS,
    VolleyAIController,
    flight_jitter,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import volley_levels  # noqa: E402


def test_levels_are_frozen_documented_sets_and_keywords_override_them():
    assert DEFAULT_LEVEL == "normal" and set(VOLLEY_LEVELS) == {"easy", "normal", "hard"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        VOLLEY_LEVELS["hard"].miss = 0.0
    c = VolleyAIController()
    assert c.level == "normal" and c.miss == VOLLEY_LEVELS["normal"].miss
    hard = VolleyAIController(level="hard", max_send_speed=8.5, target_depth=12.0)
    assert (hard.max_send_speed, hard.deep_x, hard.target_depth) == (8.5, 12.0, 12.0)
    assert hard.miss == VOLLEY_LEVELS["hard"].miss
    assert VOLLEY_LEVELS["hard"].max_send_speed != 8.5  # the level itself is untouched
    easy, normal, hard = (VOLLEY_LEVELS[k] for k in ("easy", "normal", "hard"))
    assert easy.miss > normal.miss > hard.miss  # the harder, the surer
    assert easy.reaction_x < normal.reaction_x < hard.reaction_x  # and the sooner it runs


@pytest.mark.parametrize("bad", ["expert", "", None, 1])
def test_a_bad_level_is_refused(bad):
    with pytest.raises(ValueError, match="level must be one of"):
        VolleyAIController(level=bad)


def test_it_aims_away_from_the_other_player():
    c = VolleyAIController(level="hard", aim_error=0.0)
    flight = 2.0 * c.send_rise_factor * c._outgoing_rise(-10.0) / c.game.params.g
    deep = c.out_speed_for(-6.0, 2.8, -10.0, other_x=3.0)  # the other player near the net
    short = c.out_speed_for(-6.0, 2.8, -10.0, other_x=20.0)  # the other player deep
    assert deep == c.out_speed_for(-6.0, 2.8, -10.0)  # no other player: deep
    assert -6.0 + deep * flight > 10.0 > -6.0 + short * flight > 0.0
    off = VolleyAIController(level="hard", aim_error=0.0, aim=False)
    assert off.out_speed_for(-6.0, 2.8, -10.0, other_x=20.0) == deep


def test_flight_jitter_is_one_number_per_free_flight():
    g = 9.81
    obs = np.zeros(24)

    def at(t, vx, vy0, y0):
        o = obs.copy()
        o[8], o[9], o[10], o[11] = -3.0 + vx * t, y0 + vy0 * t - 0.5 * g * t * t, vx, vy0 - g * t
        return o.astype(np.float32)

    first = [flight_jitter(at(t, -4.0, 8.0, 3.0), g) for t in np.linspace(0.0, 1.5, 16)]
    assert all(j == first[0] for j in first) and -1.0 <= first[0] < 1.0
    other = [flight_jitter(at(0.0, vx, 8.0, 3.0), g) for vx in (-4.5, -5.0, -5.5, -6.0)]
    assert len({first[0], *other}) == 5


def test_computer_games_end_at_every_level():
    for level in VOLLEY_LEVELS:
        result = volley_levels.play_game(level, level, seed=8100)
        assert result.ended, f"{level} against itself did not finish a game"
        assert max(result.score) == 5 and result.lets == 0


def test_the_harder_level_wins():
    # docs/two_player.md: hard beats easy in 58 of 60 games (seeds 8100-8119, 8200-8219,
    # both sides); four games, sides alternating, must go at least 3 : 1.
    first, second = volley_levels.wins(volley_levels.play_pair("hard", "easy", 4, 8200))
    assert first >= 3 and first + second == 4


def test_elo_orders_the_winners_and_keeps_the_mean():
    ratings = volley_levels.elo({("a", "b"): (9, 1), ("b", "c"): (8, 2), ("a", "c"): (10, 0)})
    assert ratings["a"] > ratings["b"] > ratings["c"]
    assert sum(ratings.values()) / 3 == pytest.approx(1000.0)
    env = gym.make("DrubbleVolley-v0")
    assert env.unwrapped.partner.level == DEFAULT_LEVEL
