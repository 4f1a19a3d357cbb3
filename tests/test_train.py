"""Training machinery (python -m train, train.evaluate) on tiny runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from train import cli
from train.evaluation import evaluate
from train.sb3 import checkpoints

ROOT = Path(__file__).resolve().parents[1]

TINY = [
    "--env", "Drubble-v0",
    "--n-envs", "2",
    "--hyperparams", "n_steps=128", "batch_size=128", "n_epochs=1", "eval_freq=512",
    "checkpoint_freq=512", "n_eval_episodes=2", "policy_kwargs={net_arch: [8, 8]}",
    "--no-progress", "--video-steps", "20", "--final-eval-seeds", "2",
]


def _train(out, timesteps=1024, extra=()):
    return cli.main(["--out", str(out), "--timesteps", str(timesteps), *TINY, *extra])


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "tiny"
    assert _train(out) == 0
    return out


def test_the_default_runs_policy_loads_from_drubble_gym_alone(tiny_run):
    """The run's portable export is what drubble_gym loads, acting as the torch policy."""
    from drubble_gym.controllers import PolicyController
    from drubble_gym.controllers.portable import PortablePolicy
    from train.policies.load import load_run_policy

    portable = PolicyController.from_run(tiny_run)
    assert isinstance(portable, PortablePolicy)
    torch_policy = load_run_policy(tiny_run)
    env = gym.make("Drubble-v0")
    obs, _ = env.reset(seed=5)
    for _ in range(50):
        a = portable.act(obs)
        np.testing.assert_allclose(a, torch_policy.act(obs), atol=1e-6)
        obs, *_ = env.step(a)


def test_training_writes_every_artefact(tiny_run):
    out = tiny_run
    for name in ["run.json", "model.zip", "vecnormalize.pkl", "best_model.zip",
                 "best_vecnormalize.pkl", "learning_curve.png", "policy.gif",
                 "final_eval.json", "eval/evaluations.npz", "policy.npz", "best_policy.npz"]:
        assert (out / name).is_file(), name
    # the default config trains on the native vector env: one monitor CSV for all envs
    assert [p.name for p in (out / "monitor" / "seg0").glob("*.monitor.csv")] == [
        "vector.monitor.csv"]
    assert any((out / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    ckpts = checkpoints.checkpoints(out)
    assert [n for n, _, _ in ckpts] == [512, 1024]
    assert all(vn is not None for _, _, vn in ckpts)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["timesteps_done"] == 1024
    assert run["env_id"] == "Drubble-v0" and run["hyperparams"]["n_steps"] == 128
    assert run["baseline"] == "lqr"
    assert run["baseline_eval_seeds_return"] is not None  # the baseline line on the plot
    # what it ran on: the CPU and the builds that decide its numbers
    import torch

    machine = run["machine"]
    assert machine["cpu"] and machine["cpus"] >= 1
    assert machine["packages"]["torch"] == torch.__version__
    assert set(machine["packages"]) >= {"numpy", "numba", "gymnasium", "stable_baselines3"}
    # PNG and GIF are real images
    from PIL import Image

    with Image.open(out / "policy.gif") as gif:
        assert gif.n_frames >= 5
    with Image.open(out / "learning_curve.png") as png:
        assert png.size[0] > 300
    data = np.load(out / "eval" / "evaluations.npz")
    assert list(data["timesteps"]) == [512, 1024]


def test_resume_continues_from_the_last_checkpoint(tiny_run, tmp_path):
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(tiny_run, out)
    assert cli.main(["--resume", str(out), "--timesteps", "2048", "--no-progress",
                       "--video-steps", "0", "--final-eval-seeds", "0"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["timesteps_done"] == 2048 and run["segments"] == 2
    assert [n for n, _, _ in checkpoints.checkpoints(out)][-1] == 2048
    assert list((out / "monitor" / "seg1").glob("*.monitor.csv"))
    data = np.load(out / "eval" / "evaluations.npz")  # earlier evaluations kept
    assert list(data["timesteps"]) == [512, 1024, 1536, 2048]
    from stable_baselines3 import PPO

    assert PPO.load(out / "model.zip", device="cpu").num_timesteps == 2048


def test_ctrl_c_saves_a_checkpoint_and_resume_finishes(tmp_path, monkeypatch):
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= 300:
                raise KeyboardInterrupt
            return True

    original = PPO.learn

    def learn(self, *args, callback=None, **kwargs):
        return original(self, *args, callback=CallbackList([callback, Interrupt()]), **kwargs)

    monkeypatch.setattr(PPO, "learn", learn)
    out = tmp_path / "run"
    assert _train(out, timesteps=1024) == 130
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted"
    n, path, vn = checkpoints.checkpoints(out)[-1]
    assert n == run["timesteps_done"] == 300 and vn is not None
    assert not (out / "model.zip").exists()
    monkeypatch.setattr(PPO, "learn", original)
    assert cli.main(["--resume", str(out), "--no-progress", "--video-steps", "0",
                       "--final-eval-seeds", "0"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["timesteps_done"] >= 1024


def test_evaluate_reports_return_on_benchmark_seeds(tiny_run):
    result = evaluate.evaluate_run(tiny_run, seeds=range(3), compare_baseline=True)
    assert result["n"] == 3 and len(result["returns"]) == 3
    assert np.isfinite(result["mean"]) and -30 <= result["mean"] <= 500
    assert result["baseline"] == "lqr"
    assert result["baseline_mean"] > result["mean"]  # a 1k-step policy is no match for LQR
    # the same, from the command line
    proc = subprocess.run(
        [sys.executable, "-m", "train", "evaluate", str(tiny_run), "--seeds", "2", "--json"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    cli = json.loads(proc.stdout)
    assert cli["n"] == 2 and cli["returns"] == pytest.approx(result["returns"][:2])


# ----------------------------------------------------------------- bad input


def test_unknown_env_id_is_a_clear_error(tmp_path):
    with pytest.raises(SystemExit, match="unknown env id 'Drubble-v9'.*Drubble-v0"):
        cli.main(["--env", "Drubble-v9", "--out", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()


def test_occupied_output_folder_is_refused(tiny_run, tmp_path):
    with pytest.raises(SystemExit, match="holds another run.*--overwrite"):
        _train(tiny_run)
    assert (tiny_run / "model.zip").is_file()  # untouched
    stranger = tmp_path / "notes"
    stranger.mkdir()
    (stranger / "mine.txt").write_text("keep me")
    with pytest.raises(SystemExit, match="not empty"):
        _train(stranger, extra=["--overwrite"])
    assert (stranger / "mine.txt").read_text() == "keep me"


def test_overwrite_replaces_a_run(tmp_path):
    out = tmp_path / "run"
    args = ["--final-eval-seeds", "0", "--video-steps", "0"]
    assert _train(out, timesteps=256, extra=args) == 0
    assert _train(out, timesteps=512, extra=["--overwrite", *args]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["timesteps_done"] == 512 and run["segments"] == 1


def test_missing_and_corrupt_model_are_clear_errors(tiny_run, tmp_path):
    with pytest.raises(SystemExit, match="not a training run"):
        cli.main(["evaluate", str(tmp_path)])
    with pytest.raises(SystemExit, match="run folder not found"):
        cli.main(["evaluate", str(tmp_path / "absent")])
    import shutil

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / "model.zip").unlink()
    with pytest.raises(SystemExit, match="model file not found"):
        cli.main(["evaluate", str(run), "--seeds", "1"])
    (run / "model.zip").write_bytes(b"PK\x03\x04 definitely not a model")
    with pytest.raises(SystemExit, match="corrupt"):
        cli.main(["evaluate", str(run), "--seeds", "1"])
    # corrupt checkpoints stop a resume with a message, not a traceback
    for _, path, _ in checkpoints.checkpoints(run):
        path.write_bytes(b"garbage")
    with pytest.raises(SystemExit, match="no valid checkpoint.*corrupt checkpoint"):
        cli.main(["--resume", str(run), "--timesteps", "4096", "--no-progress"])
    with pytest.raises(SystemExit, match="cannot resume"):
        cli.main(["--resume", str(tmp_path / "absent")])


def test_bad_hyperparameter_override(tmp_path):
    with pytest.raises(SystemExit, match="key=value"):
        cli.main(["--out", str(tmp_path / "x"), "--hyperparams", "n_steps"])


def test_config_file_entries():
    from train.sb3.config import load_hyperparams, ppo_kwargs

    cfg, found = load_hyperparams("Drubble-v0")
    assert found and cfg["vec_env"] == "native" and isinstance(cfg["n_timesteps"], float)
    assert cfg["normalize"] == {"norm_obs": True, "norm_reward": False}
    assert cfg["policy"] == "MirrorSymmetricPolicy"
    kw = ppo_kwargs(cfg)
    assert kw["n_steps"] == cfg["n_steps"] and kw["policy_kwargs"]["log_std_init"] < 0
    initial = float(cfg["learning_rate"].removeprefix("lin_"))
    assert callable(kw["learning_rate"]) and kw["learning_rate"](0.5) == pytest.approx(initial / 2)
    assert "n_envs" not in kw and "eval_freq" not in kw and "vec_env" not in kw
    _, found = load_hyperparams("CartPole-v1")
    assert not found


def test_subprocess_envs(tmp_path):
    out = tmp_path / "sub"
    assert _train(out, timesteps=512, extra=["--subproc", "--final-eval-seeds", "0",
                                             "--video-steps", "0"]) == 0
    assert len(list((out / "monitor" / "seg0").glob("*.monitor.csv"))) == 2
    assert (out / "model.zip").is_file()


def test_another_entry_trains_from_its_own_settings_into_its_own_folder(tmp_path, monkeypatch):
    """``--entry NAME`` reads ``<env id>/NAME`` of the hyperparameter file (its ``seed``
    too) and writes ``runs/<env id>-NAME``; an unknown entry is refused naming the others."""
    import yaml

    config = tmp_path / "ppo.yml"
    config.write_text(yaml.safe_dump({
        "Drubble-v0": {"n_envs": 2},
        "Drubble-v0/small": {"n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1,
                             "seed": 7, "eval_freq": 128, "n_eval_episodes": 1,
                             "policy_kwargs": {"net_arch": [8]}}}))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="no entry 'Drubble-v0/robust'.*other entries of "
                                         "Drubble-v0: small"):
        cli.main(["--entry", "robust", "--config", str(config), "--timesteps", "128"])
    assert not (tmp_path / "runs").exists()
    assert cli.main(["--entry", "small", "--config", str(config), "--timesteps", "128",
                     "--no-progress", "--video-steps", "0", "--final-eval-seeds", "1"]) == 0
    run = json.loads((tmp_path / "runs" / "Drubble-v0-small" / "run.json").read_text())
    assert run["entry"] == "small" and run["seed"] == 7
    assert run["hyperparams"]["n_steps"] == 64
