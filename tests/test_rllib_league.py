"""League self-play on RLlib (``train/rllib/league.py``): a tiny run and its resume, the
pool, the mapping, the mirrored views the shared module sees, and refused input."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="ray[rllib] is not installed (pip install -e '.[rllib]')")

from train import cli  # noqa: E402
from train.rllib import league as lg  # noqa: E402

TINY = ["train_batch_size=200", "minibatch_size=200", "num_epochs=1", "snapshot_every=1",
        "pool_max=2", "stats_steps=400", "checkpoint_every=2", "fcnet_hiddens=[16, 16]",
        "eval_levels=[normal]", "env_kwargs={points_to_win: 1, time_limit: 2.0}"]


def read_progress(run):
    with open(run / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """Four iterations of 200 env steps (2 s episodes) and one whole game against the
    computer, then resumed for two more iterations without an evaluation."""
    out = tmp_path_factory.mktemp("league") / "run"
    status = cli.main(["--backend", "rllib", "--self-play", "--out", str(out),
                       "--timesteps", "800", "--hyperparams", *TINY, "eval_games=1"])
    assert status == 0
    first = {"progress": read_progress(out), "pool": lg.snapshots_in(lg.latest_checkpoint(out)),
             "final_eval": json.loads((out / "final_eval.json").read_text()),
             "run": json.loads((out / "run.json").read_text())}
    status = cli.main(["--backend", "rllib", "--self-play", "--resume", str(out),
                       "--timesteps", "1200",
                       "--hyperparams", "eval_games=0"])
    assert status == 0
    return out, first


def test_training_writes_the_run_and_plays_whole_games(run_dir):
    out, first = run_dir
    assert [int(r["env_steps"]) for r in first["progress"]] == [200, 400, 600, 800]
    run = first["run"]
    assert run["backend"] == "rllib-league" and run["env_id"] == "DrubbleVolley-v0"
    assert run["iteration"] == 4 and run["env_steps"] == 800 and run["train_s"] > 0
    # one-point training games: the score entries are held at 0
    assert run["obs_stats"]["fixed"] == {"22": 0.0, "23": 0.0}
    row = first["final_eval"]["against"]["computer (normal)"]
    assert row["games"] == 1 and row["first_seed"] == 100000
    assert row["won"] + row["lost"] + row["unfinished"] == 1
    assert first["final_eval"]["checkpoint"] == "checkpoints/iter_000004"
    assert "| computer (normal) |" in (out / "games.md").read_text()


def test_the_pool_grows_every_iteration_and_keeps_the_newest(run_dir):
    out, first = run_dir
    assert [int(r["pool_size"]) for r in first["progress"]] == [1, 2, 2, 2]
    assert first["pool"] == ("main_v000003", "main_v000004")
    # the resumed run rebuilt its league from the checkpoint and went on adding to it
    assert lg.snapshots_in(lg.latest_checkpoint(out)) == ("main_v000005", "main_v000006")


def test_resume_continues_the_counters(run_dir):
    out, _ = run_dir
    rows = read_progress(out)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    assert [int(r["env_steps"]) for r in rows][-2:] == [1000, 1200]
    assert float(rows[-1]["time_s"]) > float(rows[3]["time_s"])
    run = json.loads((out / "run.json").read_text())
    assert (run["iteration"], run["env_steps"], run["checkpoint"]) == (6, 1200, "iter_000006")


def test_a_snapshot_holds_mains_weights_of_its_iteration(run_dir):
    import torch

    out, _ = run_dir
    ckpt = lg.latest_checkpoint(out)
    main, newest, older = (lg.league_controller(ckpt, m).module
                           for m in ("main", "main_v000006", "main_v000005"))
    a, b, c = main.state_dict(), newest.state_dict(), older.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)  # main trained on after that one
    with pytest.raises(ValueError, match="no module|not a league checkpoint"):
        lg.league_controller(ckpt, "main_v000001")  # dropped from the pool


def test_the_mapping_draws_side_and_opponent_per_episode():
    mapping = lg.LeagueMapping(("main_v000001", "main_v000002"), computer_share=0.5,
                               self_share=0.2)
    draws = [mapping.match(f"{k:032x}") for k in range(4000)]
    opponents = [o for _, o in draws]
    assert abs(opponents.count("computer") / 4000 - 0.5) < 0.03
    assert abs(opponents.count("main") / 4000 - 0.2) < 0.03
    for snap in mapping.snapshots:
        assert abs(opponents.count(snap) / 4000 - 0.15) < 0.03
    assert abs(sum(side for side, _ in draws) / 4000 - 0.5) < 0.03
    episode = SimpleNamespace(id_="ab" * 16)
    side, opponent = mapping.match(episode.id_)
    agents = [mapping(agent, episode) for agent in lg.AGENTS]
    assert agents[side] == "main" and agents[1 - side] == opponent  # both calls agree
    empty = lg.LeagueMapping((), computer_share=0.0, self_share=0.5)
    assert {empty.match(f"{k:032x}")[1] for k in range(200)} == {"main", "computer"}


def test_the_resumed_league_samples_mirrored_views_with_its_snapshots(run_dir):
    """The league rebuilt from the run's last checkpoint, as ``--resume`` builds it: its
    EnvRunner's snapshots hold the checkpoint's weights; in sampled episodes main plays
    both sides, and on either side it sees itself at x < 0 and the other player at
    x > 0 (its own frame); a snapshot added now reaches the EnvRunner with main's
    weights; the score is held at 0 in the module's input."""
    import ray
    import torch

    out, _ = run_dir
    run = json.loads((out / "run.json").read_text())
    ckpt = lg.latest_checkpoint(out)
    snapshots = lg.snapshots_in(ckpt)
    lg.start_ray(None, 1)
    algo = lg.build_league_config(run["settings"], run["obs_stats"], run["seed"],
                                  snapshots=snapshots, iteration=run["iteration"]).build_algo()
    try:
        algo.restore_from_path(str(ckpt.resolve()))
        lg.push_to_env_runners(algo, snapshots)
        runner = algo.env_runner
        saved = lg.league_controller(ckpt, snapshots[-1]).module.state_dict()
        live = runner.module[snapshots[-1]].state_dict()
        assert set(live) <= set(saved) and all(torch.equal(saved[k], live[k]) for k in live)
        mapping = algo.callbacks[0].mapping
        assert mapping.snapshots == snapshots
        sides = set()
        for _ in range(8):
            for episode in runner.sample(num_episodes=1, random_actions=False):
                side, opponent = mapping.match(episode.id_)
                agent, other = lg.AGENTS[side], lg.AGENTS[1 - side]
                assert episode.module_for(agent) == "main"
                assert episode.module_for(other) == opponent
                obs = np.asarray(episode.agent_episodes[agent].get_observations())
                assert (obs[:, 0] < 0).all() and (obs[:, 14] > 0).all()
                sides.add(side)
        assert sides == {0, 1}
        env = lg.create_league_env({"env_kwargs": {"points_to_win": 1}})
        obs, _ = env.reset(seed=3)
        p0, p1 = obs["player_0"], obs["player_1"]
        assert p1[0] == pytest.approx(-p0[14]) and p1[8] == pytest.approx(-p0[8])
        result = {}
        algo.callbacks[0].on_train_result(algorithm=algo, result=result)  # iteration 7
        new_id = "main_v000007"
        assert result["league_pool"] == [snapshots[-1], new_id]
        assert snapshots[0] not in runner.module  # dropped beyond pool_max
        state = algo.learner_group.get_state(components="learner/rl_module/main")
        main = state["learner"]["rl_module"]["main"]
        snap = runner.module[new_id].state_dict()
        assert set(snap) <= set(main) and "obs_std" in snap
        assert all(np.array_equal(np.asarray(main[k]), snap[k].numpy()) for k in snap)
        x = torch.from_numpy(np.stack([p0, p0]).astype(np.float32))
        x[1, 22] = 3.0
        t = runner.module["main"].transform(x)
        assert torch.equal(t[0], t[1])
    finally:
        algo.stop()
        ray.shutdown()


def test_bad_input_is_refused_in_one_line(tmp_path):
    def refused(argv, match):
        with pytest.raises(SystemExit, match=match):
            cli.main(["--backend", "rllib", "--self-play", "--out", str(tmp_path / "r"), *argv])

    refused(["--hyperparams", "pool_size=3"], r"^error: unknown league settings \['pool_size'\]")
    refused(["--env", "DrubbleDouble-v0"], r"trains \['DrubbleVolley-v0'\].*not 'DrubbleDouble")
    refused(["--hyperparams", "computer_share=0.7", "self_share=0.5"], "at most 1")
    refused(["--hyperparams", "eval_levels=[expert]"], r"unknown computer level\(s\) \['expert'\]")
    refused(["--hyperparams", "snapshot_every=0"], "snapshot_every must be a whole number >= 1")
    refused(["--seed", "100000"], "evaluation seeds 100000..100019 overlap the training seeds")
    refused(["--max-minutes", "0"], "--max-minutes must be positive")
    refused(["--resume", str(tmp_path)], "is not an RLlib league run")
    assert not (tmp_path / "r").exists()
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x.txt").write_text("x")
    with pytest.raises(SystemExit, match="is not empty"):
        cli.main(["--backend", "rllib", "--self-play", "--out", str(tmp_path / "busy")])


def test_the_cli_dispatches_rllib_self_play_to_the_league():
    assert cli.trainer_for(["--backend", "rllib", "--self-play"])[0] is cli.RLLIB_LEAGUE
    verb, rest = cli.trainer_for(["--backend", "rllib", "--env", "DrubbleVolley-v0"])
    assert verb is cli.RLLIB_LEAGUE and rest == ["--env", "DrubbleVolley-v0"]
    assert cli.trainer_for(["--backend", "rllib", "--env", "DrubbleDouble-v0"])[0] is cli.RLLIB
