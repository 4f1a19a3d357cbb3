"""One episode loop: drubble_gym.benchmark.runner.run_episode, its hooks, and the matches and
games that count their figures through it (the same figures as their own loops gave)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from drubble_gym.benchmark import games, runner
from drubble_gym.benchmark.runner import run_episode
from drubble_gym.controllers import ZeroController
from drubble_gym.controllers.volley_ai import DoubleAIController, VolleyAIController
from train.evaluation import matches


def _counting(monkeypatch, *modules):
    """Count the calls of run_episode made through ``modules``."""
    calls = []

    def counted(*args, **kwargs):
        calls.append(kwargs.get("where", ""))
        return runner.run_episode(*args, **kwargs)

    for module in modules:
        monkeypatch.setattr(module, "run_episode", counted)
    return calls


def test_the_hooks_see_every_step_and_leave_the_figures_alone():
    env = gym.make("Drubble-v0")
    plain = run_episode(env, ZeroController(), seed=3)
    started, seen = [], []
    hooked = run_episode(env, ZeroController(), seed=3,
                         start=lambda obs, info: started.append((obs.copy(), info)),
                         observe=lambda *step: seen.append(step))
    obs0, _ = env.reset(seed=3)
    assert len(started) == 1 and np.array_equal(started[0][0], obs0)
    assert len(seen) == hooked["length"] == plain["length"]
    assert [s[1] for s in seen] == list(hooked["rewards"])
    assert seen[-1][2:4] == (hooked["terminated"], hooked["truncated"])
    assert seen[-1][4] is hooked["info"]
    assert hooked["return"] == plain["return"]
    assert np.array_equal(hooked["actions"], plain["actions"])
    assert np.array_equal(hooked["seat_error"], plain["seat_error"])


def test_stop_ends_the_episode_after_the_step_it_accepts():
    env = gym.make("Drubble-v0")
    full = run_episode(env, ZeroController(), seed=1)
    steps = []
    cut = run_episode(env, ZeroController(), seed=1, observe=lambda *s: steps.append(1),
                      stop=lambda info: len(steps) == 7)
    assert full["length"] > 7 and cut["length"] == 7 and len(steps) == 7
    assert not (cut["terminated"] or cut["truncated"])
    assert np.array_equal(cut["rewards"], full["rewards"][:7])


# The loops the matches and games had before they went through run_episode, kept as the
# reference their figures must equal exactly.

def _old_play_points(player, opponent, serves, server, rally_time_limit=30.0, first_seed=0):
    env = gym.make("DrubbleVolley-v0", opponent=opponent, points_to_win=1,
                   rally_time_limit=rally_time_limit)
    won, lost, lets, rallies, touched, sent_over = 0, 0, 0, [], 0, 0
    for seed in range(first_seed, first_seed + serves):
        obs, _ = env.reset(seed=seed, options={"server": [server]})
        player.reset()
        rally = 0
        x = env.unwrapped.ball[0]
        touch = over = False
        while True:
            obs, r, term, trunc, info = env.step(player.act(obs))
            rally = max(rally, info["rally_hits"])
            touch |= bool(info["impact"]) and info["ball"][0] < 0.0
            over |= x < 0.0 <= info["ball"][0]
            x = info["ball"][0]
            if info["let"] or term or trunc:
                break
        won += r > 0
        lost += r < 0
        lets += r == 0
        rallies.append(rally)
        touched += touch
        sent_over += over
    return {"won": int(won), "lost": int(lost), "lets": int(lets), "served": serves,
            "rally_mean": float(np.mean(rallies)), "rally_max": int(np.max(rallies)),
            "touched": int(touched), "sent_over": int(sent_over)}


def _old_play_double(player, partner, seeds):
    env = gym.make("DrubbleDouble-v0", partner=partner)
    step_time = env.unwrapped.task.step_time
    bounces, scores, times = [], [], []
    for seed in range(seeds):
        obs, _ = env.reset(seed=seed)
        player.reset()
        steps = 0
        while True:
            obs, _, term, trunc, info = env.step(player.act(obs))
            steps += 1
            if term or trunc:
                break
        bounces.append(info["bounces"])
        scores.append(info["score"])
        times.append(steps * step_time)
    return {"bounces": float(np.mean(bounces)), "bounces_std": float(np.std(bounces)),
            "score": float(np.mean(scores)), "score_std": float(np.std(scores)),
            "time": float(np.mean(times)), "games": seeds}


def _old_play_game(player, opponent, seed, server):
    env = gym.make("DrubbleVolley-v0", opponent=opponent)
    controller = games.build_controller(player, env)
    obs, _ = env.reset(seed=seed, options={"server": [server]})
    controller.reset()
    step_time = env.unwrapped.task.step_time
    result = games.GameResult((0, 0), False, 0.0)
    steps = rally_start = 0
    while True:
        obs, _, terminated, truncated, info = env.step(controller.act(obs))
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
            return result


@pytest.mark.parametrize("server, first_seed, limit", [(0, 0, 30.0), (1, 5, 30.0),
                                                       (0, 0, 2.0)])
def test_volley_points_go_through_run_episode_with_the_same_figures(monkeypatch, server,
                                                                    first_seed, limit):
    computer = VolleyAIController()
    old = _old_play_points(computer, VolleyAIController(), 3, server, limit, first_seed)
    calls = _counting(monkeypatch, matches)
    new = matches.play_points(computer, VolleyAIController(), 3, server, limit, first_seed)
    assert new == old and len(calls) == 3
    if limit == 2.0:
        assert new["lets"] == 3  # each point stopped at its let


def test_double_games_go_through_run_episode_with_the_same_figures(monkeypatch):
    player = DoubleAIController()
    old = _old_play_double(player, "game_ai", 2)
    calls = _counting(monkeypatch, matches)
    assert matches.play_double(player, "game_ai", 2) == old and len(calls) == 2


def test_a_volley_game_goes_through_run_episode_with_the_same_figures(monkeypatch):
    def player(env):
        return VolleyAIController.from_env(env, level="normal")

    old = _old_play_game(player, VolleyAIController(level="hard"), 3, 1)
    calls = _counting(monkeypatch, games)
    new = games.play_game(player, VolleyAIController(level="hard"), seed=3, server=1)
    assert dataclasses.asdict(new) == dataclasses.asdict(old) and len(calls) == 1
    assert new.ended and len(new.rally_times) == sum(new.score) + new.lets
