"""``python -m train [VERB]``: the one command line of the training package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from train import cli

ROOT = Path(__file__).resolve().parents[1]


def test_no_verb_is_fit_and_the_env_profile_picks_the_trainer():
    assert cli.split_verb(["--env", "Drubble-v0"]) == ("fit", ["--env", "Drubble-v0"])
    assert cli.split_verb(["evaluate", "runs/x"]) == ("evaluate", ["runs/x"])
    verb, rest = cli.trainer_for(["--env", "DrubbleJuggle-v0", "--timesteps", "9"])
    assert verb.module == "train.pipeline" and rest == ["--env", "DrubbleJuggle-v0",
                                                        "--timesteps", "9"]
    for env_id in ("DrubbleVolley-v0", "DrubbleDouble-v0"):  # their profiles train by self-play
        verb, rest = cli.trainer_for(["--env", env_id])
        assert verb.module == "train.selfplay.entry" and rest == ["--env", env_id]
        verb, rest = cli.trainer_for(["--env", env_id, "--self-play", "--timesteps", "9"])
        assert verb.module == "train.selfplay.cli" and rest == ["train", "--env", env_id,
                                                                "--timesteps", "9"]
    verb, rest = cli.trainer_for(["--backend", "rllib", "--seed", "3"])
    assert (verb.module, verb.entry, rest) == ("train.pipeline", "rllib_", ["--seed", "3"])
    verb, rest = cli.trainer_for(["--self-play", "--timesteps", "5"])
    assert verb.module == "train.selfplay.cli" and rest == ["train", "--timesteps", "5"]


def test_every_verb_module_parses_and_runs():
    import importlib

    for name, verb in {**cli.VERBS, "rllib": cli.RLLIB}.items():
        module = importlib.import_module(verb.module)
        assert callable(getattr(module, f"{verb.entry}run")), name
        assert callable(getattr(module, f"{verb.entry}parse_args", None)
                        or getattr(module, f"{verb.entry}build_parser")), name


def test_bad_verbs_and_refusals_are_one_line_errors(capsys):
    with pytest.raises(SystemExit, match="unknown verb 'fitt'.*evaluate"):
        cli.main(["fitt"])
    # a ValueError of a verb ends in one error line, not a traceback
    with pytest.raises(SystemExit, match="^error: unknown env id 'Nope-v0'"):
        cli.main(["benchmark", "--env", "Nope-v0", "--seeds", "1"])
    assert cli.main(["--help"]) == 0 and "leaderboard" in capsys.readouterr().out


def test_python_dash_m_train_is_the_entry(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "train", "selfplay", "train", "--timesteps",
                           "-5", "--out", str(tmp_path / "r")], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip() == "error: --timesteps must be a whole number >= 0, got -5"
    assert not (tmp_path / "r").exists()


def test_self_play_refuses_bad_timesteps_in_one_line(tmp_path):
    """python -m train --self-play --timesteps -5: the refusal, without a traceback."""
    proc = subprocess.run([sys.executable, "-m", "train", "--self-play", "--timesteps", "-5",
                           "--out", str(tmp_path / "r")], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert (proc.returncode, proc.stderr.strip()) == (
        1, "error: --timesteps must be a whole number >= 0, got -5")
    assert "Traceback" not in proc.stdout + proc.stderr and not (tmp_path / "r").exists()


def test_the_rllib_trainer_takes_the_sb3_trainers_common_flags(capsys):
    from train.rllib import backend

    args = backend.build_parser().parse_args(["--no-progress", "--no-tensorboard",
                                              "--video-steps", "10", "--threads", "1"])
    assert args.no_progress and args.no_tensorboard and args.video_steps == 10
    with pytest.raises(SystemExit, match="--residual applies to the Stable-Baselines3"):
        cli.main(["--backend", "rllib", "--residual", "lqr"])
