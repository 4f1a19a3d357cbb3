"""Tests of the self-play run folder's safety (never written over, locked while training,
nothing left by a failed start) and of ``select``: the best snapshot kept on seeds the
benchmark does not play."""

from __future__ import annotations

import json
import shutil

import pytest

pytest.importorskip("stable_baselines3")

from train import cli  # noqa: E402
from train.evaluation import matches  # noqa: E402
from train.runs.lock import RunInUseError, RunLock  # noqa: E402
from train.selfplay import (
    fit,  # noqa: E402
    select,  # noqa: E402
)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("select") / "run"
    fit.train(out, timesteps=128, n_envs=2, join_every=1, seed=0, n_steps=32,
                   normalize=True, points_to_win=1)
    return out


def _fresh_copy(run_folder, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(run_folder, copy)
    return copy


def test_train_refuses_a_folder_that_holds_a_run_and_keeps_it(run_folder):
    def files():
        return {str(p.relative_to(run_folder)): (p.stat().st_mtime_ns, p.stat().st_size)
                for p in run_folder.rglob("*")}

    before = files()
    with pytest.raises(ValueError, match="holds another run"):
        fit.train(run_folder, timesteps=64, n_envs=2, join_every=1, seed=1)
    assert files() == before


def test_train_refuses_a_folder_with_other_files(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="is not empty"):
        fit.train(tmp_path, timesteps=64, n_envs=2, join_every=1, seed=0)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_train_refuses_a_locked_folder(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    lock = RunLock(out).acquire()  # as a training process holds it
    try:
        with pytest.raises(RunInUseError):
            fit.train(out, timesteps=64, n_envs=2, join_every=1, seed=0)
    finally:
        lock.release()


def test_a_finished_run_leaves_no_lock_and_no_temporary_files(run_folder):
    names = {p.name for p in run_folder.rglob("*")}
    assert ".train.lock" not in names
    assert not [n for n in names if n.endswith(".tmp")]


def test_a_failed_start_in_an_empty_folder_leaves_it_empty(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("the vector env failed")

    monkeypatch.setattr(fit, "TallyingVecEnv", broken)
    with pytest.raises(RuntimeError, match="vector env failed"):
        fit.train(tmp_path, timesteps=64, n_envs=2, join_every=1, seed=0)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(RuntimeError, match="vector env failed"):  # a folder it makes goes
        fit.train(tmp_path / "new", timesteps=64, n_envs=2, join_every=1, seed=0)
    assert not (tmp_path / "new").exists()


def test_a_run_that_fails_after_its_first_snapshot_removes_what_it_wrote(tmp_path,
                                                                          monkeypatch):
    from stable_baselines3 import PPO

    def broken(self, *args, **kwargs):
        assert (tmp_path / "pool" / "snapshot_0.zip").is_file()  # the first snapshot is out
        raise KeyboardInterrupt

    monkeypatch.setattr(PPO, "learn", broken)
    with pytest.raises(KeyboardInterrupt):
        fit.train(tmp_path, timesteps=64, n_envs=2, join_every=1, seed=0)
    assert list(tmp_path.iterdir()) == []


def test_select_keeps_the_policy_with_the_largest_share(run_folder, tmp_path, monkeypatch):
    run = _fresh_copy(run_folder, tmp_path)
    shares = {"snapshot_0": (3, 2), "snapshot_2": (4, 1), "snapshot_4": (4, 1), "final": (1, 1)}

    def fake_snapshots(run_, serves, every, rally_time_limit, first_seed):
        assert (run_, serves, every, first_seed) == (run, 3, 2, 500)
        with pytest.raises(RunInUseError):  # select holds the run's lock while it plays
            RunLock(run).acquire()
        return [{"player": k, "won": w, "lost": lo, "lets": 2 * serves - w - lo,
                 "share": w / (w + lo)} for k, (w, lo) in shares.items()]

    monkeypatch.setattr(select, "snapshots", fake_snapshots)
    chosen = select.select(run, serves=3, every=2, first_seed=500)
    # the first of the two equal shares, not the later one, not the final policy
    assert chosen["player"] == "snapshot_2" and chosen["model"] == "pool/snapshot_2.zip"
    assert (run / "best_model.zip").read_bytes() == (run / "pool/snapshot_2.zip").read_bytes()
    assert ((run / "best_vecnormalize.pkl").read_bytes()
            == (run / "pool/snapshot_2.pkl").read_bytes())
    on_disk = json.loads((run / "best.json").read_text())
    assert on_disk["first_seed"] == 500 and on_disk["serves"] == 3 and on_disk["share"] == 0.8
    assert [c["player"] for c in on_disk["candidates"]] == list(shares)
    assert not (run / ".train.lock").exists()


def test_select_then_benchmark_the_best_on_other_seeds(run_folder, tmp_path):
    run = _fresh_copy(run_folder, tmp_path)
    chosen = select.select(run, serves=1, every=100, first_seed=1000)
    # every=100: the first snapshot and the final policy are the only candidates
    assert [c["player"] for c in chosen["candidates"]] == ["snapshot_0", "final"]
    assert (run / "best_model.zip").read_bytes() == (run / chosen["model"]).read_bytes()
    assert (run / "snapshots_seed1000.md").is_file()
    figures = matches.benchmark(run, serves=1, pool_serves=1, pool_max=3, which="best")
    assert figures["against"]["computer player"]["points"] == 2
    assert "best" in figures["elo"]
    assert (run / "benchmark_best.md").is_file() and not (run / "benchmark.md").exists()


def test_select_refuses_when_no_point_was_decided(run_folder, tmp_path, monkeypatch):
    run = _fresh_copy(run_folder, tmp_path)
    monkeypatch.setattr(select, "snapshots", lambda *a: [
        {"player": "final", "won": 0, "lost": 0, "lets": 2, "share": float("nan")}])
    with pytest.raises(ValueError, match="nothing to select"):
        select.select(run, serves=1, every=1)
    assert not (run / "best_model.zip").exists() and not (run / ".train.lock").exists()


def test_select_refuses_a_locked_run_and_bad_arguments(run_folder, tmp_path):
    run = _fresh_copy(run_folder, tmp_path)
    lock = RunLock(run).acquire()
    try:
        with pytest.raises(RunInUseError):
            select.select(run, serves=1, every=1)
    finally:
        lock.release()
    with pytest.raises(ValueError, match="--first-seed"):
        select.select(run, serves=1, every=1, first_seed=-3)
    with pytest.raises(ValueError, match="--serves"):
        select.select(run, serves=0, every=1)
    with pytest.raises(ValueError, match="model.zip"):
        select.select(tmp_path / "nothing", serves=1, every=1)


def test_benchmark_of_the_best_refuses_seeds_the_selection_played(run_folder, tmp_path):
    run = _fresh_copy(run_folder, tmp_path)
    with pytest.raises(ValueError, match="no best policy"):
        matches.benchmark(run, serves=1, pool_serves=1, which="best")
    select.select(run, serves=2, every=100, first_seed=3)
    with pytest.raises(ValueError, match="overlap the benchmark's 0..9"):
        matches.benchmark(run, serves=10, pool_serves=1, which="best")
    (run / "best.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt"):
        matches.benchmark(run, serves=1, pool_serves=1, which="best")
    with pytest.raises(ValueError, match="which must be"):
        matches.benchmark(run, serves=1, pool_serves=1, which="latest")


def test_cli_select_and_the_benchmarks_best(run_folder, tmp_path, monkeypatch):
    seen = {}
    monkeypatch.setattr(select, "select", lambda *a: seen.setdefault("select", a))
    monkeypatch.setattr(matches, "benchmark", lambda *a: seen.setdefault("benchmark", a))
    monkeypatch.setattr(matches, "games_benchmark",
                        lambda *a: seen.setdefault("games", a) and {"against": {}, "elo": {}})
    monkeypatch.chdir(tmp_path)
    (tmp_path / "r").mkdir()
    cli.main(["selfplay", "select", "--policy", "r", "--serves", "7"])
    assert seen["select"][1:] == (7, 5, select.SELECT_FIRST_SEED, matches.RALLY_TIME_LIMIT)
    cli.main(["selfplay", "benchmark", "--policy", "r", "--which", "best"])
    assert seen["benchmark"][-1] == "best"
    # python -m train benchmark plays the kept policy in whole games
    cli.main(["benchmark", "--env", "DrubbleVolley-v0", "--policy", "r", "--policy-best",
              "--seeds", "9"])
    assert seen["games"][1:] == (9, 0, "best", 20)  # 20 league games a pair
    assert json.loads((tmp_path / "r" / "games.json").read_text())["which"] == "best"
