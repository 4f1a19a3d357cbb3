"""Runs that are never lost: atomic checkpoints, resume from the newest valid
one, the run-folder lock, SIGTERM, and start-up failures that leave nothing."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from train import cli  # noqa: E402
from train.sb3 import checkpoints

ROOT = Path(__file__).resolve().parents[1]
HYPERPARAMS = ["n_steps=128", "batch_size=128", "n_epochs=1", "eval_freq=512",
               "checkpoint_freq=512", "n_eval_episodes=1", "policy_kwargs={net_arch: [8, 8]}"]
QUIET = ["--n-envs", "2", "--no-progress", "--no-tensorboard", "--video-steps", "0",
         "--final-eval-seeds", "0"]


def _train(out, timesteps=1024, extra=(), hyperparams=()):
    return cli.main(["--out", str(out), "--timesteps", str(timesteps), *QUIET,
                       "--hyperparams", *HYPERPARAMS, *hyperparams, *extra])


@pytest.fixture(scope="module")
def run_1024(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    assert _train(out) == 0
    assert [n for n, _, _ in checkpoints.checkpoints(out)] == [512, 1024]
    return out


# ----------------------------------------------------------------- checkpoints


def test_a_checkpoint_is_complete_or_absent(run_1024, tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from train.profiles.envs import make_env

    env = VecNormalize.load(str(run_1024 / "vecnormalize.pkl"),
                            DummyVecEnv([lambda: make_env("Drubble-v0")]))
    model = PPO.load(run_1024 / "model.zip", env=env, device="cpu")

    def save_half_then_fail(target):
        data = b"PK\x03\x04 the first bytes of a model"
        if hasattr(target, "write"):
            target.write(data)
        else:
            Path(target).write_bytes(data)
        raise OSError("disk full")

    model.save = save_half_then_fail
    with pytest.raises(OSError, match="disk full"):
        checkpoints.save_checkpoint(model, tmp_path)
    folder = tmp_path / "checkpoints"
    assert not list(folder.glob("ppo_*_steps.zip"))  # no half-written model
    assert [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []


def test_resume_skips_a_truncated_checkpoint(run_1024, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(run_1024, out)
    newest = out / "checkpoints" / "ppo_1024_steps.zip"
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])
    assert cli.main(["--resume", str(out), "--timesteps", "1536", *QUIET]) == 0
    printed = capsys.readouterr().out
    assert "skipping checkpoint ppo_1024_steps.zip: corrupt checkpoint" in printed
    assert "from ppo_512_steps.zip" in printed
    run = json.loads((out / "run.json").read_text())
    assert run["timesteps_done"] == 1536 and run["status"] == "done"


def test_resume_skips_a_model_without_its_statistics(run_1024, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(run_1024, out)
    (out / "checkpoints" / "ppo_vecnormalize_1024_steps.pkl").unlink()
    assert cli.main(["--resume", str(out), "--timesteps", "1024", *QUIET]) == 0
    printed = capsys.readouterr().out
    assert ("skipping checkpoint ppo_1024_steps.zip: model without its normalization "
            "statistics") in printed
    assert "from ppo_512_steps.zip" in printed


# ----------------------------------------------------------------- lock and SIGTERM


def _wait_for(predicate, proc, timeout=240.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return
        if proc.poll() is not None:
            raise AssertionError(f"training ended early: {proc.stderr.read()}")
        time.sleep(0.5)
    raise AssertionError("timed out")


def test_a_live_run_is_locked_and_sigterm_checkpoints_it(tmp_path):
    out = tmp_path / "live"
    cmd = [sys.executable, "-m", "train", "--out", str(out), "--timesteps", "100000000",
           *QUIET, "--hyperparams", *HYPERPARAMS]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        def running():
            try:
                run = json.loads((out / "run.json").read_text())
            except (FileNotFoundError, json.JSONDecodeError):
                return False
            return run["status"] == "running" and bool(checkpoints.checkpoints(out))

        _wait_for(running, proc)
        with pytest.raises(SystemExit, match=rf"in use by another training process \(pid "
                                             rf"{proc.pid}"):
            cli.main(["--resume", str(out), *QUIET])
        with pytest.raises(SystemExit, match="in use by another training process"):
            _train(out, extra=["--overwrite"])
        assert proc.poll() is None  # the live run is untouched
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted"
    n, model, stats = checkpoints.checkpoints(out)[-1]
    assert n == run["timesteps_done"] > 0
    assert checkpoints.checkpoint_problem(model, stats, needs_stats=True) is None
    assert not (out / ".train.lock").exists()
    # a lock file left by a dead process does not block
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (out / ".train.lock").write_text(f"pid {dead}: python -m train\n")
    assert cli.main(["--resume", str(out), "--timesteps", str(n + 256), *QUIET]) == 0
    assert json.loads((out / "run.json").read_text())["status"] == "done"


# ----------------------------------------------------------------- start-up failures


@pytest.mark.parametrize("bad, message", [
    (["n_steps=abc"], "n_steps must be a positive integer, not 'abc'"),
    (["gamma=high"], "gamma must be a number"),
    (["bogus_argument=1"], "unknown PPO argument 'bogus_argument'"),
    (["env_kwargs={bogus: 1}"], "Drubble-v0 refuses env_kwargs"),
    (["env_kwargs={dt: -1}"], "Drubble-v0 refuses env_kwargs"),
])
def test_a_bad_start_says_one_line_and_leaves_nothing(tmp_path, bad, message):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as info:
        _train(out, timesteps=256, hyperparams=bad)
    text = str(info.value.code)
    assert text.startswith("error: ") and message in text and "\n" not in text
    assert not out.exists()
    assert _train(out, timesteps=256) == 0  # the retry with good input is not blocked


def test_a_bad_start_prints_no_traceback(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "train", "--out", str(out), *QUIET,
                           "--hyperparams", "n_steps=abc"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == ["error: bad hyperparameters: n_steps must be a positive integer, "
                     "not 'abc'"], proc.stderr
    assert not out.exists()


def test_an_empty_out_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="--out must name a folder"):
        cli.main(["--out", "", "--timesteps", "256", *QUIET])
    with pytest.raises(SystemExit, match="--resume must name a folder"):
        cli.main(["--resume", ""])
    assert os.listdir(tmp_path) == []
