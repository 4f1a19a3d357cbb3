"""Minari datasets from the controllers (train.datasets) and the human recording."""

from __future__ import annotations

import numpy as np
import pytest

minari = pytest.importorskip("minari")
pytest.importorskip("h5py")

import gymnasium as gym  # noqa: E402

import drubble_gym  # noqa: E402, F401
from drubble_gym.controllers import LQRController  # noqa: E402
from drubble_gym.play.recording import EpisodeRecorder  # noqa: E402
from train import cli  # noqa: E402
from train.offline import datasets  # noqa: E402

SEEDS = [7, 8, 9]


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


def _spec(env_id: str, name: str) -> datasets.DatasetSpec:
    return next(s for s in datasets.DATASETS if s.env_id == env_id and s.name == name)


def _replay(dataset) -> None:
    """Every episode's actions, replayed from its recorded seed, give its observations."""
    env = dataset.recover_environment()
    metadata = dataset.storage.get_episode_metadata(dataset.episode_indices)
    for episode, meta in zip(dataset.iterate_episodes(), metadata):
        obs, _ = env.reset(seed=int(meta["seed"]), options=meta.get("options"))
        assert np.array_equal(obs, episode.observations[0])
        for t, action in enumerate(episode.actions):
            obs, reward, terminated, truncated, _ = env.step(action)
            assert np.array_equal(obs, episode.observations[t + 1])
            assert reward == pytest.approx(episode.rewards[t], abs=1e-12)
            assert terminated == episode.terminations[t]
        assert episode.terminations[-1] or episode.truncations[-1]


@pytest.mark.parametrize("env_id,name", [("Drubble-v0", "lqr"), ("Drubble-v0", "mixed"),
                                         ("DrubbleJuggle-v0", "game-ai")])
def test_dataset_built_loads_back_and_replays(root, env_id, name):
    spec = _spec(env_id, name)
    summary = datasets.build(spec, SEEDS)
    assert spec.dataset_id in minari.list_local_datasets()
    data = minari.load_dataset(spec.dataset_id)
    assert data.total_episodes == len(SEEDS)
    assert data.storage.metadata["algorithm_name"] == spec.algorithm
    assert data.storage.metadata["ref_min_score"] == pytest.approx(summary["ref_min_score"])
    assert data.storage.metadata["ref_max_score"] == pytest.approx(summary["ref_max_score"])
    assert summary["ref_max_score"] > summary["ref_min_score"]
    returns = [float(np.sum(ep.rewards)) for ep in data.iterate_episodes()]
    assert np.mean(returns) == pytest.approx(summary["mean_return"])
    if name != "mixed":  # the noiseless controller is the reference
        assert summary["mean_return"] == pytest.approx(summary["ref_max_score"])
    else:
        assert summary["mean_return"] < summary["ref_max_score"]
    env = data.recover_environment()
    assert env.spec.id == env_id and isinstance(env.unwrapped, gym.Env)
    _replay(data)
    with pytest.raises(FileExistsError):
        datasets.build(spec, SEEDS)


def test_mixed_actions_are_noisy_and_clipped(root):
    env = gym.make("Drubble-v0")
    recorder, _ = datasets.collect(
        env, lambda i, s: datasets.MixedBehaviour(env, i, s), SEEDS)
    lqr = LQRController.from_env(env)
    ep = recorder.episodes[0]  # index 0: LQR with noise 0.1
    clean = np.array([np.clip(lqr.act(o), -1, 1) for o in ep["observations"][:-1]])
    noise = np.stack(ep["actions"]) - clean
    assert 0.05 < np.std(noise) < 0.15
    assert np.all(np.abs(np.stack(ep["actions"])) <= 1.0)


def test_ppo_dataset_from_a_tiny_run(root, tmp_path):

    run = tmp_path / "run"
    assert cli.main(["--out", str(run), "--timesteps", "256", "--env", "Drubble-v0",
                       "--n-envs", "2", "--hyperparams", "n_steps=128", "batch_size=128",
                       "n_epochs=1", "eval_freq=100000", "checkpoint_freq=100000",
                       "policy_kwargs={net_arch: [8, 8]}", "--no-progress",
                       "--video-steps", "0", "--final-eval-seeds", "1",
                       "--no-tensorboard"]) == 0
    assert cli.main(["datasets", "--only", "Drubble-v0/ppo", "--policy", str(run),
                          "--episodes", "2", "--first-seed", "3"]) == 0
    data = minari.load_dataset("drubble/Drubble-v0/ppo-v0")
    assert data.total_episodes == 2 and "PPO" in data.storage.metadata["algorithm_name"]
    _replay(data)


def test_without_a_run_the_ppo_sets_are_skipped(root, capsys):
    assert cli.main(["datasets", "--only", "Drubble-v0/ppo", "DrubbleJuggle-v0/ppo"]) == 0
    out = capsys.readouterr().out
    assert out.count("skip") == 2 and minari.list_local_datasets() == {}


def test_recorder_drops_empty_episodes_and_keeps_throw_options(root):
    env = EpisodeRecorder(gym.make("DrubbleJuggle-v0"))
    for _ in range(3):  # aiming: resets without a step
        env.reset(seed=5, options={"throw": (60.0, 12.0)})
    for _ in range(20):
        env.step(np.zeros(4, dtype=np.float32))
    env.reset(seed=6)
    env.step(np.ones(4, dtype=np.float32))
    data = env.save("drubble/DrubbleJuggle-v0/human-test-v0", algorithm_name="human",
                    description="test", author="t", author_email="t", code_permalink="t")
    assert data.total_episodes == 2
    eps = list(data.iterate_episodes())
    assert len(eps[0].actions) == 20 and eps[0].truncations[-1]
    meta = data.storage.get_episode_metadata([0])
    assert int(next(iter(meta))["seed"]) == 5
    _replay(data)
    with pytest.raises(ValueError, match="no episode"):
        EpisodeRecorder(gym.make("Drubble-v0")).save("drubble/x/y-v0")


def test_offline_bc_trains_and_is_benchmarked(root, tmp_path):
    pytest.importorskip("d3rlpy")
    import json

    from train.offline import learn as offline

    datasets.build(_spec("Drubble-v0", "lqr"), SEEDS)
    out = tmp_path / "bc"
    assert cli.main(["offline", "bc", "--steps", "30", "--eval-seeds", "2", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["dataset"] == "drubble/Drubble-v0/lqr-v0" and result["transitions"] == 1500
    assert result["learned_over_lqr"] == pytest.approx(
        result["learned"]["mean"] / result["lqr"]["mean"])
    import d3rlpy

    controller = offline.D3rlpyController(d3rlpy.load_learnable(str(out / "model.d3")))
    a = controller.act(np.zeros(8, dtype=np.float32))
    assert a.shape == (4,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1)
