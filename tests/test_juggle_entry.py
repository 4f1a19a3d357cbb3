"""The DrubbleJuggle-v0 entry of train/hyperparams/ppo.yml: native vector env, a tiny run of it."""

from __future__ import annotations

import json

from train import cli
from train.profiles.envs import BENCHMARK_SEEDS
from train.sb3.config import load_hyperparams


def test_juggle_entry_trains_on_the_native_vector_env_off_the_benchmark_seeds():
    cfg, found = load_hyperparams("DrubbleJuggle-v0")
    assert found and cfg["vec_env"] == "native" and cfg["env_kwargs"] == {"shaping": True}
    # the evaluations that choose best_model never play the benchmark seeds 0..99
    assert cfg["eval_seed_start"] >= BENCHMARK_SEEDS
    assert not cfg.get("benchmark_eval_episodes")
    assert cfg["n_envs"] * cfg["n_steps"] % cfg["batch_size"] == 0


def test_tiny_run_of_the_juggle_entry(tmp_path):
    out = tmp_path / "juggle"
    assert cli.main([
        "--env", "DrubbleJuggle-v0", "--out", str(out), "--timesteps", "1024",
        "--hyperparams", "n_envs=4", "n_steps=256", "batch_size=512", "n_epochs=1",
        "eval_freq=1024", "n_eval_episodes=2", "checkpoint_freq=1024",
        "--no-progress", "--video-steps", "0", "--final-eval-seeds", "1",
    ]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["hyperparams"]["vec_env"] == "native"
    assert [p.name for p in (out / "monitor" / "seg0").glob("*.monitor.csv")] == [
        "vector.monitor.csv"]
    final = json.loads((out / "final_eval.json").read_text())
    assert final["baseline"] == "game_ai" and final["baseline_figures"]["bounces"] == 24.0
    assert "bounces" in final["figures"]
    assert (out / "policy.npz").is_file()  # the run loads from drubble_gym alone
