"""GameAIController (the game's computer player) and the benchmark's rows on DrubbleJuggle-v0."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import drubble_gym  # noqa: F401  (registers the env ids)
from drubble_gym.controllers import Controller, ZeroController
from drubble_gym.controllers.game_ai import _DIFFICULTIES, GameAIController
from drubble_gym.envs.juggle import DIFFICULTIES
from train import cli  # noqa: E402
from train.evaluation import benchmark
from train.profiles.registry import JUGGLE

COLUMNS = ["controller", *(c.key for c in JUGGLE.columns)]
SEEDS = range(10)
# Measured on easy, seeds 0..9 (and 0..99): the default controller keeps every throw up
# for the whole minute, 24 scored bounces each; the bound leaves a wide margin.
MIN_MEAN_BOUNCES = 15.0


@pytest.fixture(scope="module")
def easy_rows():
    controllers = {
        "zero": ZeroController(),
        "predictive": GameAIController.from_env,
        "game": lambda env: GameAIController.from_env(env, tilt="game"),
    }
    rows = benchmark.nominal_rows("DrubbleJuggle-v0", controllers, SEEDS, {"difficulty": "easy"})
    return {r["controller"]: r for r in rows}


def test_difficulty_table_matches_the_env():
    assert _DIFFICULTIES == DIFFICULTIES


def test_from_env_reads_the_task():
    env = gym.make("DrubbleJuggle-v0", difficulty="silly", restitution=0.7, dt=0.025, mp=60.0)
    c = GameAIController.from_env(env)
    env.close()
    assert isinstance(c, Controller)
    assert c.seat_half_width == 0.25 and c.pace == 1.2 and c.dt == 0.025
    assert c.restitution == 0.7 and c.params.mp == 60.0
    assert c.game_dt == pytest.approx(1.2 * 0.025)
    assert c.name == "game_ai"


def test_constructor_defaults_and_errors():
    c = GameAIController(difficulty="easy")
    assert (c.seat_half_width, c.pace) == (0.35, 0.85)
    assert GameAIController(seat_half_width=0.4).seat_half_width == 0.4
    with pytest.raises(ValueError, match="tilt"):
        GameAIController(tilt="sideways")
    with pytest.raises(ValueError, match="difficulty"):
        GameAIController(difficulty="impossible")


@pytest.mark.parametrize("vx, vy", [(0.0, -10.0), (3.0, -12.0), (-2.0, -8.0), (6.0, -11.0)])
def test_predictive_tilt_sends_the_ball_forward_at_out_speed(vx, vy):
    """Reflect the incoming velocity off the chosen (static) seat with restitution e."""
    c = GameAIController(restitution=0.8, out_speed=1.0)
    th = c.predictive_tilt(vx, vy)
    n = np.array([-math.sin(th), math.cos(th)])
    v = np.array([vx, vy])
    out = v - (1.0 + 0.8) * (v @ n) * n
    assert out[0] == pytest.approx(1.0, abs=1e-6)
    assert out[1] > 0.0


def test_predict_impact():
    c = GameAIController(difficulty="easy")
    obs = np.zeros(13, dtype=np.float32)
    obs[9], obs[10], obs[12] = 2.0, 0.0, 4.9 + 0.2  # ball 4.9 m above touching, at rest
    t, dx, vx, vy = c.predict(obs)
    assert t == pytest.approx(math.sqrt(2 * 4.9 / 9.81), rel=1e-5)
    assert dx == pytest.approx(2.0 * t) and vx == 2.0 and vy == pytest.approx(-9.81 * t)
    obs[12], obs[10] = -1.0, -1.0  # below the seat, falling: never comes down to it
    assert c.predict(obs) is None


def test_actions_are_normalized(easy_rows):
    env = gym.make("DrubbleJuggle-v0", difficulty="easy")
    c = GameAIController.from_env(env)
    obs, _ = env.reset(seed=0)
    c.reset()
    for _ in range(200):
        a = c.act(obs)
        assert a.shape == (4,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
        obs, *_ = env.step(a)
    env.close()


def test_game_ai_keeps_the_ball_up_on_easy(easy_rows):
    r = easy_rows["predictive"]
    assert r["bounces_mean"] >= MIN_MEAN_BOUNCES
    assert r["length_game_s_mean"] > 50.0  # full episodes: most run the whole minute
    assert r["dropped_frac"] <= 0.2


def test_zero_scores_nothing(easy_rows):
    r = easy_rows["zero"]
    assert r["bounces_mean"] == 0.0 and r["score_mean"] == 0.0 and r["dropped_frac"] == 1.0


def test_predictive_tilt_beats_the_game_tilt(easy_rows):
    """Both keep the ball up for the whole minute (their bounce counts differ by less than
    one: the flights last slightly differently); the predictive tilt carries the ball
    forward at about 1 m/s, so it goes about 6x as far and scores about 6x as much."""
    pred, game = easy_rows["predictive"], easy_rows["game"]
    assert game["bounces_mean"] >= 3.0
    assert pred["bounces_mean"] >= game["bounces_mean"] - 1.0
    assert pred["distance_mean"] > 3.0 * game["distance_mean"]
    assert pred["score_mean"] > 3.0 * game["score_mean"]


def test_juggle_rows_and_markdown():
    controllers = {"zero": ZeroController(), "game_ai": GameAIController.from_env}
    rows = benchmark.nominal_rows("DrubbleJuggle-v0", controllers=controllers, seeds=range(3),
                          env_kwargs={"difficulty": "easy", "time_limit": 10.0})
    assert [r["controller"] for r in rows] == ["zero", "game_ai"]
    for r in rows:
        assert list(r) == COLUMNS
        for k in COLUMNS[1:]:
            assert isinstance(r[k], (int, float)) and math.isfinite(r[k]), k
        assert r["episodes"] == 3
    assert rows[1]["length_steps_mean"] == pytest.approx(math.ceil(10.0 / (0.85 * 0.02)))
    assert rows[1]["length_game_s_mean"] == pytest.approx(10.0, abs=0.02)
    assert rows[1]["bounces_mean"] >= 3.0
    md = benchmark.markdown_table(rows, JUGGLE.cells, "title")
    lines = md.strip().splitlines()
    assert lines[0] == "### title"
    assert lines[2].startswith("| controller | bounces |")
    assert lines[3].startswith("|---|")
    assert len(lines) == 4 + len(rows) and all(line.startswith("| ") for line in lines[4:])


def test_juggle_rows_bad_input():
    with pytest.raises(ValueError):
        benchmark.nominal_rows("DrubbleJuggle-v0", controllers={}, seeds=[0])
    with pytest.raises(ValueError):
        benchmark.nominal_rows("DrubbleJuggle-v0", controllers={"zero": ZeroController()}, seeds=[])
    with pytest.raises(TypeError):
        benchmark.nominal_rows("DrubbleJuggle-v0", controllers={"x": 3}, seeds=[0])


def test_train_benchmark_hands_the_juggle_env_to_the_juggle_benchmark(tmp_path, capsys):

    assert cli.main(["benchmark", "--env", "DrubbleJuggle-v0", "--seeds", "2", "--out",
                     str(tmp_path),
                           "--no-robustness", "--quiet"]) == 0
    rows = (tmp_path / "juggle_benchmark.csv").read_text().splitlines()
    assert len(rows) == 1 + 4  # header + zero, random, game_ai, game_ai_game_tilt
    assert "| game_ai |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--policy"):
        cli.main(["benchmark", "--env", "DrubbleJuggle-v0", "--seeds", "1", "--out", str(tmp_path),
                        "--policy", str(tmp_path / "no-such-run"), "--quiet"])
