"""``python -m train tune``: short ASHA sweeps on both backends (2 trials, tiny budgets)."""

from __future__ import annotations

import csv
import math

import pytest
import yaml

pytest.importorskip("ray.tune", reason="ray[tune] is not installed (pip install -e '.[rllib]')")

from train import cli  # noqa: E402
from train.rllib import backend as rb  # noqa: E402
from train.rllib import tune as sweep  # noqa: E402
from train.sb3.config import load_hyperparams, parse_overrides  # noqa: E402


def read_trials(out):
    with open(out / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


def best_row(rows, metric):
    return max(rows, key=lambda r: float(r[metric]))


def test_overrides_survive_the_command_line():
    values = {"learning_rate": 3.2e-4, "gamma": 0.99, "n_epochs": 10,
              "policy_kwargs": {"net_arch": [16, 16]}}
    assert parse_overrides(sweep.overrides_to_cli(values)) == values
    nested = {"env_runners": {"episode_return_mean": 1.5}}
    assert sweep._lookup(nested, "env_runners/episode_return_mean") == 1.5
    assert sweep._lookup(nested, "env_runners/missing") is None


def test_rllib_sweep_writes_the_best_config(tmp_path):
    out = tmp_path / "rllib"
    status = cli.main(["tune", "--backend", "rllib", "--num-samples", "2", "--timesteps", "8192",
                         "--out", str(out), "--hyperparams", "train_batch_size=4096",
                         "num_envs_per_env_runner=8", "module={pi: [16, 16], vf: [16, 16]}"])
    assert status == 0
    rows = read_trials(out)
    assert len(rows) == 2
    assert all(1 <= int(r["iterations"]) <= 2 for r in rows)  # max_t = 8192 / 4096
    top = best_row(rows, sweep.RLLIB_METRIC)
    table = yaml.safe_load((out / "best.yml").read_text())
    assert list(table) == ["Drubble-v0"]
    # the file is a valid --config for the RLlib backend and holds the best trial's values
    cfg = rb.hyperparams_for("Drubble-v0", out / "best.yml")
    assert math.isclose(cfg["lr"], float(top["lr"]))
    assert cfg["num_epochs"] == int(top["num_epochs"])
    assert cfg["minibatch_size"] == int(top["minibatch_size"])
    assert cfg["train_batch_size"] == 4096 and cfg["module"]["pi"] == [16, 16]


def test_sb3_sweep_runs_train_per_trial(tmp_path):
    out = tmp_path / "sb3"
    status = cli.main(["tune", "--backend", "sb3", "--num-samples", "2", "--timesteps", "1024",
                         "--rungs", "2", "--eval-seeds", "2", "--out", str(out),
                         "--hyperparams", "n_envs=2", "n_steps=256", "batch_size=128",
                         "policy_kwargs={net_arch: [16, 16]}"])
    assert status == 0
    rows = read_trials(out)
    assert len(rows) == 2
    assert all(1 <= int(r["iterations"]) <= 2 for r in rows)
    # each trial ran python -m train: its run folder holds the SB3 artefacts
    runs = sorted((out / "tune").rglob("run/final_eval.json"))
    assert len(runs) == 2
    top = best_row(rows, sweep.SB3_METRIC)
    cfg, found = load_hyperparams("Drubble-v0", out / "best.yml")
    assert found
    assert math.isclose(cfg["learning_rate"], float(top["learning_rate"]))
    assert cfg["n_epochs"] == int(top["n_epochs"]) and cfg["n_steps"] == 256


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit, match="num-samples"):
        cli.main(["tune", "--num-samples", "0"])
    with pytest.raises(SystemExit, match="unknown env id"):
        cli.main(["tune", "--env", "Drubbel-v0"])
