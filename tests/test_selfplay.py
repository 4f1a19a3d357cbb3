"""Tests of train/selfplay/: the self-play trainer, the point benchmark, the computer player
table (tiny budgets)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from drubble_gym.controllers import ZeroController  # noqa: E402
from drubble_gym.controllers.volley_ai import VolleyAIController  # noqa: E402
from train import cli  # noqa: E402
from train.evaluation import matches  # noqa: E402
from train.policies.load import load_snapshot  # noqa: E402
from train.selfplay import (
    fit,  # noqa: E402
    select,  # noqa: E402
)
from train.selfplay.pool import BatchPoolOpponents  # noqa: E402


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("selfplay") / "run"
    run = fit.train(out, timesteps=256, n_envs=2, join_every=1, seed=0,
                         computer_share=0.5, n_steps=64, shaping=1.0, points_to_win=1,
                         normalize=True, computer_share_end=0.25, log_every=1)
    return out, run


def test_train_writes_the_model_the_pool_and_run_json(tiny_run):
    out, run = tiny_run
    assert (out / "model.zip").is_file()
    on_disk = json.loads((out / "run.json").read_text())
    assert on_disk == run
    assert run["timesteps_done"] >= 256
    assert run["computer_share"] == 0.5 and run["n_steps"] == 64
    assert run["computer_share_end"] == 0.25
    assert run["env_kwargs"] == {"shaping": 1.0, "points_to_win": 1}
    # the share goes linearly from 0.5 to 0.25 over the timesteps
    shares = [row["computer_share"] for row in run["log"]]
    assert shares[0] < 0.5 and shares[-1] == pytest.approx(0.25) and shares == sorted(
        shares, reverse=True)
    # the untrained policy, then one snapshot per PPO update (join_every=1)
    assert run["pool"][0] == "snapshot_0.zip" and len(run["pool"]) >= 2
    for name in run["pool"]:
        assert (out / "pool" / name).is_file()
        # each snapshot keeps the normalization statistics it was trained with
        assert (out / "pool" / name).with_suffix(".pkl").is_file()
    assert (out / "vecnormalize.pkl").is_file()
    first = load_snapshot(out / "pool" / "snapshot_0.zip")
    last = load_snapshot(out / "pool" / run["pool"][-1])
    assert first.vecnormalize is not None
    assert not np.allclose(first.vecnormalize.obs_rms.mean, last.vecnormalize.obs_rms.mean)


def test_batch_pool_opponents_act_per_env_with_their_own_policy(tiny_run):
    out, run = tiny_run
    pool = [out / "pool" / name for name in run["pool"]]
    computer = VolleyAIController()
    opp = BatchPoolOpponents(6, pool, seed=0, computer=computer, computer_share=0.5,
                                      slots=2)
    opp.reset()
    assert len(opp.picked) == 2 and opp.picked[0].model is not None
    assert (opp.assignment >= -1).all() and (opp.assignment < 2).all()
    env = gym.make("DrubbleVolley-v0", opponent=None)
    obs = []
    for seed in range(6):
        env.reset(seed=seed)
        obs.append(env.unwrapped.partner_observation)
    obs = np.array(obs)
    actions = opp.act(obs)
    for i in range(6):
        k = opp.assignment[i]
        expected = computer.act(obs[i]) if k == -1 else opp.picked[k].act(obs[i])
        np.testing.assert_allclose(actions[i], expected, atol=1e-6)
    kinds = set()
    for _ in range(20):  # redrawn many times: both kinds appear
        opp.redraw(np.arange(6))
        kinds |= set(opp.is_computer().tolist())
    assert kinds == {True, False}
    always = BatchPoolOpponents(50, pool, computer=computer, computer_share=1.0)
    always.reset()
    assert always.is_computer().all()
    never = BatchPoolOpponents(50, pool, computer=computer, computer_share=0.0)
    never.reset()
    assert not never.is_computer().any()
    half = BatchPoolOpponents(200, pool, seed=3, computer=computer, computer_share=0.5)
    half.reset()
    assert 0.35 < half.is_computer().mean() < 0.65
    with pytest.raises(ValueError, match="computer_share"):
        BatchPoolOpponents(2, pool, computer=computer, computer_share=1.5)
    with pytest.raises(ValueError, match="slots"):
        BatchPoolOpponents(2, pool, slots=0)
    with pytest.raises(ValueError, match="computer"):
        BatchPoolOpponents(2, pool, computer_share=0.5)


def test_train_stops_at_the_wall_clock_budget(tmp_path):
    run = fit.train(tmp_path / "r", timesteps=10_000_000, n_envs=1, join_every=100,
                         seed=1, max_minutes=1e-4, n_steps=32)
    assert run["timesteps_done"] < 10_000_000


def test_train_rejects_a_bad_budget(tmp_path):
    with pytest.raises(ValueError, match="max_minutes"):
        fit.train(tmp_path / "r", timesteps=64, n_envs=1, join_every=1, seed=0,
                       max_minutes=0.0, n_steps=32)


def test_play_points_accounts_for_every_serve():
    zero = ZeroController()
    for server in (0, 1):
        res = matches.play_points(zero, ZeroController(), 3, server)
        assert res["won"] + res["lost"] + res["lets"] == 3
        # nobody hits the serve: it falls on the server's own half, the receiver scores
        assert (res["lost"] if server == 0 else res["won"]) == 3
        assert res["rally_max"] == 0
        assert res["touched"] == res["sent_over"] == 0


def test_play_points_counts_the_touches_and_the_balls_sent_over():
    computer = VolleyAIController()
    res = matches.play_points(computer, "game_ai", 4, 0)
    # the computer player returns its own serve over the net in every point
    assert res["touched"] == res["sent_over"] == 4
    res = matches.play_points(computer, "zero", 3, 1)
    # the zero opponent never sends its serve over: nothing to touch or send back
    assert res["touched"] == res["sent_over"] == 0 and res["won"] == 3


def test_play_points_from_another_first_seed_plays_other_starts():
    computer = VolleyAIController()
    res = [matches.play_points(computer, "game_ai", 3, 0, first_seed=k)["rally_mean"]
           for k in (0, 0, 500)]
    assert res[0] == res[1] and res[2] != res[0]


def test_a_rally_shorter_than_the_limit_is_a_let():
    computer = VolleyAIController()
    # no point is decided in the serve's first second: both become lets
    res = matches.play_points(computer, "game_ai", 2, 0, rally_time_limit=1.0)
    assert res["lets"] == 2 and res["won"] == res["lost"] == 0
    res = matches.play_points(computer, "game_ai", 2, 0, rally_time_limit=120.0)
    assert res["won"] + res["lost"] + res["lets"] == 2


def test_computer_table_has_both_serving_sides(capsys):
    results = matches.computer(serves=1)
    assert len(results) == 2
    for res in results:
        assert res["won"] + res["lost"] + res["lets"] == 1
        assert res["rally_max"] >= 1  # the server at least hits its own serve
    assert capsys.readouterr().out.count("| player ") == 2


def test_benchmark_writes_the_tables_and_the_elo_plot(tiny_run):
    out, run = tiny_run
    result = matches.benchmark(out, serves=1, pool_serves=1, pool_max=3)
    assert set(result["against"]) == {"computer player", "random", "zero"}
    for figures in result["against"].values():
        assert figures["won"] + figures["lost"] + figures["lets"] == figures["points"] == 2
        assert figures["serving"] + figures["receiving"] == figures["won"]
        assert 0 <= figures["sent_over"] <= 2 and 0 <= figures["touched"] <= 2
    names = list(result["elo"])
    assert names[0] == "snapshot_0" and names[-1] == "final" and len(names) == 3
    assert abs(np.mean(list(result["elo"].values())) - 1000.0) < 1e-6
    for name in ("benchmark.md", "elo.md", "elo.png"):
        assert (out / name).stat().st_size > 0
    assert "| final |" in (out / "elo.md").read_text()


def test_benchmark_with_another_rally_limit_keeps_the_default_tables(tiny_run):
    out, _ = tiny_run
    matches.benchmark(out, serves=1, pool_serves=1, pool_max=3)
    default = (out / "benchmark.md").read_text()
    result = matches.benchmark(out, serves=1, pool_serves=1, pool_max=3, rally_time_limit=1.0)
    assert result["against"]["computer player"]["lets"] == 2  # nothing decided in 1 s
    assert (out / "benchmark.md").read_text() == default
    for name in ("benchmark_1s.md", "elo_1s.md", "elo_1s.png"):
        assert (out / name).stat().st_size > 0
    for bad in (0.0, -3.0, "long"):
        with pytest.raises(ValueError, match="--rally-time-limit"):
            matches.benchmark(out, serves=1, pool_serves=1, rally_time_limit=bad)


def test_benchmark_round_robin_keeps_to_the_default_pool_max(tiny_run, tmp_path, monkeypatch):
    import shutil

    out = tmp_path / "big"
    shutil.copytree(tiny_run[0], out)
    for k in range(1, 20):  # a pool of 20 snapshots
        for ext in (".zip", ".pkl"):
            src = out / "pool" / f"snapshot_0{ext}"
            if src.exists():
                shutil.copy(src, out / "pool" / f"snapshot_{k}{ext}")
    monkeypatch.setattr(matches, "play_points", lambda *a, **k: {
        "won": 1, "lost": 0, "lets": 0, "served": 1, "rally_mean": 0.0, "rally_max": 0,
        "touched": 0, "sent_over": 0})
    result = matches.benchmark(out, serves=1, pool_serves=1)
    assert len(result["elo"]) == matches.POOL_MAX == 12
    assert list(result["elo"])[0] == "snapshot_0" and list(result["elo"])[-2] == "snapshot_19"


def test_snapshots_plays_every_nth_snapshot_and_the_final_policy(tiny_run, capsys):
    out, run = tiny_run
    rows = select.snapshots(out, serves=1, every=2)
    pool = sorted(run["pool"], key=lambda n: int(n.split("_")[1].split(".")[0]))
    assert [r["player"] for r in rows] == [n[:-4] for n in pool[::2]] + ["final"]
    for r in rows:
        assert r["won"] + r["lost"] + r["lets"] == 2
    table = (out / "snapshots.md").read_text()
    assert table.count("\n") == len(rows) + 2 and "| final |" in table
    select.snapshots(out, serves=1, every=100, first_seed=1000)
    assert "| final |" in (out / "snapshots_seed1000.md").read_text()
    for kwargs, flag in (({"every": 0}, "--every"), ({"rally_time_limit": 0.0},
                                                      "--rally-time-limit"),
                         ({"first_seed": -1}, "--first-seed"), ({"serves": 0}, "--serves")):
        with pytest.raises(ValueError, match=flag):
            select.snapshots(out, **{"serves": 1, "every": 1, **kwargs})
    with pytest.raises(ValueError, match="model.zip"):
        select.snapshots(out / "pool", serves=1, every=1)


def test_benchmark_rejects_a_folder_without_a_model(tmp_path):
    with pytest.raises(ValueError, match="model.zip"):
        matches.benchmark(tmp_path, serves=1, pool_serves=1)


def test_benchmark_rejects_a_round_robin_too_small(tiny_run):
    out, _ = tiny_run
    with pytest.raises(ValueError, match="pool_max must be at least 3 .*got 2"):
        matches.benchmark(out, serves=1, pool_serves=1, pool_max=2)


def test_elo_ranks_the_stronger_player_first():
    ratings = matches.elo_ratings(["a", "b", "c"], {(0, 1): 0.9, (0, 2): 0.95, (1, 2): 0.7})
    assert ratings[0] > ratings[1] > ratings[2]
    assert np.mean(ratings) == pytest.approx(1000.0)


def test_evenly_spaced_keeps_the_ends():
    items = list(range(10))
    assert matches.evenly_spaced(items, None) == items
    picked = matches.evenly_spaced(items, 4)
    assert picked[0] == 0 and picked[-1] == 9 and len(picked) == 4
    with pytest.raises(ValueError, match="pool_max"):
        matches.evenly_spaced(items, 1)


def test_cli_parses_every_subcommand(monkeypatch):
    seen = {}
    monkeypatch.setattr(fit, "train", lambda *a, **k: seen.setdefault("train", (a, k)))
    monkeypatch.setattr(matches, "benchmark", lambda *a: seen.setdefault("benchmark", a))
    monkeypatch.setattr(matches, "computer", lambda *a: seen.setdefault("computer", a))
    monkeypatch.setattr(select, "snapshots", lambda *a: seen.setdefault("snapshots", a))
    monkeypatch.setattr(matches, "double_benchmark",
                        lambda *a: seen.setdefault("double", a))
    cli.main(["selfplay", "train", "--env", "DrubbleDouble-v0", "--net-arch", "128,128",
                   "--normalize", "--log-std-init", "-1"])
    assert seen["train"][0][1].env_id == "DrubbleDouble-v0"
    assert seen["train"][0][1].net_arch == (128, 128) and seen["train"][0][1].normalize
    seen.pop("train")
    cli.main(["selfplay", "train", "--out", "x", "--timesteps", "10", "--computer-share", "0.25",
                   "--max-minutes", "2", "--n-steps", "16"])
    cli.main(["selfplay", "double-benchmark", "--policy", "a", "b", "--seeds", "7",
              "--self-partner"])
    assert cli.main(["selfplay", "benchmark", "--env", "DrubbleVolley-v0", "--policy", "x",
                          "--serves", "3", "--pool-max", "4"]) == 0
    cli.main(["selfplay", "computer", "--serves", "2"])
    cli.main(["selfplay", "snapshots", "--policy", "x", "--serves", "5", "--every", "3"])
    assert seen["snapshots"][1:] == (5, 3, 30.0, 0)
    s = seen["train"][0][1]
    assert (s.timesteps, s.n_envs, s.join_every, s.seed, s.computer_share, s.max_minutes,
            s.n_steps) == (10, 8, 5, 0, 0.25, 2.0, 16)
    assert s.env_id == "DrubbleVolley-v0" and s.shaping == 0.0
    assert s.computer_share_end is None and s.net_arch == (64, 64)
    assert seen["double"][1:] == (7, True) and [p.name for p in seen["double"][0]] == ["a", "b"]
    assert seen["benchmark"][1:] == (3, 10, 4, 30.0, "final")
    assert seen["computer"] == (2, {}, 30.0)
    assert s.expert_settings == {}
    seen.clear()
    cli.main(["selfplay", "computer", "--serves", "2", "--player0-settings", "max_send_speed=8.5",
                   "--rally-time-limit", "120"])
    cli.main(["selfplay", "train", "--warm-start", "computer", "--expert-settings",
                   "max_send_speed=8.5,wait_x=-8"])
    assert seen["computer"] == (2, {"max_send_speed": 8.5}, 120.0)
    assert seen["train"][0][1].expert_settings == {"max_send_speed": 8.5, "wait_x": -8.0}


def test_cli_refuses_another_env():
    with pytest.raises(SystemExit):
        cli.main(["selfplay", "train", "--env", "DrubbleJuggle-v0"])


def test_double_benchmark_plays_the_computer_pair_and_rejects_a_bad_folder(tmp_path, capsys):
    rows = matches.double_benchmark([], seeds=1)
    assert len(rows) == 1 and rows[0]["player"] == "computer player"
    # the computer pair keeps the ball up for the whole 60 s game
    assert rows[0]["bounces"] >= 10 and rows[0]["time"] == pytest.approx(60.0)
    assert "| computer player | computer player |" in capsys.readouterr().out
    with pytest.raises(ValueError, match="model.zip"):
        matches.double_benchmark([tmp_path], seeds=1)


def test_double_training_with_the_pool_as_partner(tmp_path):
    run = fit.train(tmp_path / "d", timesteps=128, n_envs=2, join_every=1, seed=0,
                         n_steps=64, env_id="DrubbleDouble-v0", shaping=1.0,
                         computer_share=0.5)
    assert run["env_id"] == "DrubbleDouble-v0" and run["env_kwargs"] == {"shaping": True}
    rows = matches.double_benchmark([tmp_path / "d"], seeds=1, self_partner=True)
    assert [r["partner"] for r in rows] == ["computer player", "computer player", "itself"]
    with pytest.raises(ValueError, match="points_to_win"):
        fit.train(tmp_path / "e", timesteps=64, n_envs=1, join_every=1, seed=0,
                       n_steps=32, env_id="DrubbleDouble-v0", points_to_win=1)


def test_the_games_benchmark_plays_whole_games_against_every_level(tiny_run):
    out, _ = tiny_run
    result = matches.games_benchmark(out, games=2, league_games=1)
    assert list(result["against"]) == ["computer (easy)", "computer (normal)",
                                       "computer (hard)", "random", "zero"]
    for row in result["against"].values():
        assert row["won"] + row["lost"] + row["unfinished"] == 2
    # the league: the policy, its opponents, and the run's snapshots (no warm start here)
    from train.evaluation.matches import league_members

    members = set(league_members(out))
    assert members and all(name.startswith("snapshot ") for name in members)
    assert set(result["elo"]) == {"policy", *result["against"], *members}
    assert "| computer (hard) |" in (out / "games.md").read_text()
    assert (out / "games_elo.png").stat().st_size > 1000
