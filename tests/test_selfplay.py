"""Tests of train/selfplay.py: the self-play trainer, the point benchmark, the computer player
table (tiny budgets)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from drubble_gym.controllers import ZeroController  # noqa: E402
from drubble_gym.controllers.volley_ai import VolleyAIController  # noqa: E402
from train import selfplay  # noqa: E402


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("selfplay") / "run"
    run = selfplay.train(out, timesteps=128, n_envs=2, join_every=1, seed=0,
                         computer_share=0.5, n_steps=64)
    return out, run


def test_train_writes_the_model_the_pool_and_run_json(tiny_run):
    out, run = tiny_run
    assert (out / "model.zip").is_file()
    on_disk = json.loads((out / "run.json").read_text())
    assert on_disk == run
    assert run["timesteps_done"] >= 128
    assert run["computer_share"] == 0.5 and run["n_steps"] == 64
    # the untrained policy, then one snapshot per PPO update (join_every=1)
    assert run["pool"][0] == "snapshot_0.zip" and len(run["pool"]) >= 2
    for name in run["pool"]:
        assert (out / "pool" / name).is_file()


def test_train_stops_at_the_wall_clock_budget(tmp_path):
    run = selfplay.train(tmp_path / "r", timesteps=10_000_000, n_envs=1, join_every=100,
                         seed=1, max_minutes=1e-4, n_steps=32)
    assert run["timesteps_done"] < 10_000_000


def test_train_rejects_a_bad_budget(tmp_path):
    with pytest.raises(ValueError, match="max_minutes"):
        selfplay.train(tmp_path / "r", timesteps=64, n_envs=1, join_every=1, seed=0,
                       max_minutes=0.0, n_steps=32)


def test_pool_opponent_draws_the_computer_at_its_share(tiny_run):
    out, run = tiny_run
    pool = [out / "pool" / name for name in run["pool"]]
    computer = VolleyAIController()
    always = selfplay.PoolOpponent(pool, seed=0, computer=computer, computer_share=1.0)
    never = selfplay.PoolOpponent(pool, seed=0, computer=computer, computer_share=0.0)
    for _ in range(5):
        always.reset()
        never.reset()
        assert always.current is computer
        assert never.current is not computer
    half = selfplay.PoolOpponent(pool, seed=3, computer=computer, computer_share=0.5)
    draws = []
    for _ in range(200):
        half.reset()
        draws.append(half.current is computer)
    assert 0.35 < np.mean(draws) < 0.65
    with pytest.raises(ValueError, match="computer_share"):
        selfplay.PoolOpponent(pool, computer=computer, computer_share=1.5)
    with pytest.raises(ValueError, match="computer"):
        selfplay.PoolOpponent(pool, computer_share=0.5)


def test_play_points_accounts_for_every_serve():
    zero = ZeroController()
    for server in (0, 1):
        res = selfplay.play_points(zero, ZeroController(), 3, server)
        assert res["won"] + res["lost"] + res["lets"] == 3
        # nobody hits the serve: it falls on the server's own half, the receiver scores
        assert (res["lost"] if server == 0 else res["won"]) == 3
        assert res["rally_max"] == 0


def test_computer_table_has_both_serving_sides(capsys):
    results = selfplay.computer(serves=1)
    assert len(results) == 2
    for res in results:
        assert res["won"] + res["lost"] + res["lets"] == 1
        assert res["rally_max"] >= 1  # the server at least hits its own serve
    assert capsys.readouterr().out.count("| player ") == 2


def test_benchmark_writes_the_tables_and_the_elo_plot(tiny_run):
    out, run = tiny_run
    result = selfplay.benchmark(out, serves=1, pool_serves=1, pool_max=3)
    assert set(result["against"]) == {"computer player", "random", "zero"}
    for figures in result["against"].values():
        assert figures["won"] + figures["lost"] + figures["lets"] == figures["points"] == 2
        assert figures["serving"] + figures["receiving"] == figures["won"]
    names = list(result["elo"])
    assert names[0] == "snapshot_0" and names[-1] == "final" and len(names) == 3
    assert abs(np.mean(list(result["elo"].values())) - 1000.0) < 1e-6
    for name in ("benchmark.md", "elo.md", "elo.png"):
        assert (out / name).stat().st_size > 0
    assert "| final |" in (out / "elo.md").read_text()


def test_benchmark_rejects_a_folder_without_a_model(tmp_path):
    with pytest.raises(ValueError, match="model.zip"):
        selfplay.benchmark(tmp_path, serves=1, pool_serves=1)


def test_elo_ranks_the_stronger_player_first():
    ratings = selfplay._elo(["a", "b", "c"], {(0, 1): 0.9, (0, 2): 0.95, (1, 2): 0.7})
    assert ratings[0] > ratings[1] > ratings[2]
    assert np.mean(ratings) == pytest.approx(1000.0)


def test_evenly_spaced_keeps_the_ends():
    items = list(range(10))
    assert selfplay._evenly_spaced(items, None) == items
    picked = selfplay._evenly_spaced(items, 4)
    assert picked[0] == 0 and picked[-1] == 9 and len(picked) == 4
    with pytest.raises(ValueError, match="pool_max"):
        selfplay._evenly_spaced(items, 1)


def test_cli_parses_every_subcommand(monkeypatch):
    seen = {}
    monkeypatch.setattr(selfplay, "train", lambda *a: seen.setdefault("train", a))
    monkeypatch.setattr(selfplay, "benchmark", lambda *a: seen.setdefault("benchmark", a))
    monkeypatch.setattr(selfplay, "computer", lambda *a: seen.setdefault("computer", a))
    selfplay.main(["train", "--out", "x", "--timesteps", "10", "--computer-share", "0.25",
                   "--max-minutes", "2", "--n-steps", "16"])
    assert selfplay.main(["benchmark", "--env", "DrubbleVolley-v0", "--policy", "x",
                          "--serves", "3", "--pool-max", "4"]) == 0
    selfplay.main(["computer", "--serves", "2"])
    assert seen["train"][1:] == (10, 8, 5, 0, 0.25, 2.0, 16)
    assert seen["benchmark"][1:] == (3, 10, 4)
    assert seen["computer"] == (2,)


def test_cli_refuses_another_env():
    with pytest.raises(SystemExit):
        selfplay.main(["train", "--env", "DrubbleJuggle-v0"])
