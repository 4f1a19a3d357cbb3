"""Tests of train/selfplay/warmstart.py and the trainer's warm-start flags: the clone fit, the flag
checks, the run folder's warm-start record, the frozen actor of the value warm-up."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from drubble_gym.controllers.policy import load_vecnormalize_stats  # noqa: E402
from train import cli  # noqa: E402
from train.evaluation import matches  # noqa: E402
from train.profiles import players  # noqa: E402
from train.selfplay import (
    fit,  # noqa: E402
    warmstart,  # noqa: E402
)
from train.selfplay.pool import BatchPoolOpponents  # noqa: E402

ENV = "DrubbleVolley-v0"


def _policy_model() -> tuple[PPO, VecNormalize]:
    env = VecNormalize(DummyVecEnv([lambda: gym.make(ENV, opponent="zero")]))
    return PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64]}), env


def _actor_state(model: PPO) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in model.policy.state_dict().items()
            if k.startswith(("mlp_extractor.policy_net", "action_net", "log_std"))}


def _critic_state(model: PPO) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in model.policy.state_dict().items()
            if k.startswith(("mlp_extractor.value_net", "value_net"))}


def test_clone_fit_reduces_the_held_out_mse_on_computer_labels():
    expert = players.computer_for(players.ENV_ID, env_kwargs={"points_to_win": 1})
    obs, labels = warmstart.collect(ENV, expert, 6000, 12, seed=0,
                                    env_kwargs={"points_to_win": 1}, noise=0.1)
    assert obs.shape == (6000, 24) and labels.shape == (6000, 4)
    # the labels are the computer's own actions at those observations
    assert np.allclose(labels[7], expert.act(obs[7]))
    held = np.arange(len(obs)) % 5 == 0  # every fifth step held out
    model, env = _policy_model()
    warmstart.set_obs_statistics(env, obs[~held])
    assert np.allclose(env.obs_rms.mean, obs[~held].mean(axis=0), atol=1e-5)
    x_train, x_test = warmstart.normalized(env, obs[~held]), warmstart.normalized(env, obs[held])
    before = warmstart.clone_mse(model.policy, x_test, labels[held])
    warmstart.fit_actor(model.policy, x_train, labels[~held], epochs=30, lr=2e-3,
                        batch_size=256)
    after = warmstart.clone_mse(model.policy, x_test, labels[held])
    assert after < 0.25 * before, (before, after)


@pytest.mark.parametrize("kwargs, flag", [
    ({"warm_start": "imitation"}, "--warm-start"),
    ({"bc_samples": 0}, "--bc-samples"),
    ({"dagger_rounds": -1}, "--dagger-rounds"),
    ({"bc_epochs": 2.5}, "--bc-epochs"),
    ({"bc_noise": 1.5}, "--bc-noise"),
    ({"bc_eval_serves": -2}, "--bc-eval-serves"),
    ({"value_warmup_updates": -1}, "--value-warmup-updates"),
    ({"learning_rate": 0.0}, "--learning-rate"),
    ({"bc_anchor_steps": -1}, "--bc-anchor-steps"),
    ({"n_epochs": 0}, "--n-epochs"),
    ({"target_kl": -0.1}, "--target-kl"),
    ({"bc_other_players": ("random", "mirror")}, "--bc-other-players"),
])
def test_bad_warm_start_settings_raise_naming_the_flag_and_leave_no_folder(tmp_path, kwargs,
                                                                           flag):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=flag):
        fit.train(out, timesteps=64, n_envs=2, join_every=1, seed=0, **kwargs)
    assert not out.exists()


def test_the_command_line_checks_the_warm_start_too(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(SystemExit, match="--warm-start"):
        cli.main(["selfplay", "train", "--out", str(out), "--warm-start",
                  str(tmp_path / "nothing")])
    assert not out.exists()


@pytest.fixture(scope="module")
def warm_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("warm") / "run"
    run = fit.train(out, timesteps=64, n_envs=2, join_every=1, seed=0, n_steps=32,
                         points_to_win=1, normalize=True, computer_share=0.5,
                         warm_start="computer", bc_samples=400, dagger_rounds=1, bc_epochs=2,
                         bc_eval_serves=1, value_warmup_updates=1, log_std_init=-2.0,
                         bc_other_players=("zero",))
    return out, run


def test_the_run_folder_records_the_warm_start(warm_run):
    out, run = warm_run
    assert json.loads((out / "run.json").read_text()) == run
    warm = run["warm_start"]
    assert warm["source"] == "computer" and warm["dagger_rounds"] == 1
    assert [r["round"] for r in warm["rounds"]] == [0, 1]
    assert warm["train_samples"] == warm["rounds"][-1]["train_samples"]
    # the expert round's 400 steps less the held-out tenth, the DAgger round's 400 against
    # the computer and 100 against the zero player
    assert warm["other_players"] == ["zero"]
    assert warm["train_samples"] == 900 - warm["held_out"] and 0 < warm["held_out"] < 80
    assert warm["rounds"][-1]["held_out_mse"] < warm["untrained_mse"]
    clone = warm["clone_against_computer"]
    assert clone["serves_each_side"] == 1 and clone["won"] + clone["lost"] + clone["lets"] == 2
    assert run["hyperparams"]["value_warmup_updates"] == 1


def test_the_value_warm_up_trains_the_critic_only(warm_run):
    out, run = warm_run
    assert run["timesteps_done"] == 64  # one PPO update, inside the warm-up
    clone = PPO.load(str(out / "pool" / "snapshot_0.zip"), device="cpu")
    final = PPO.load(str(out / "model.zip"), device="cpu")
    for key, value in _actor_state(clone).items():
        assert np.array_equal(value, _actor_state(final)[key]), key
    assert not all(np.array_equal(v, _critic_state(final)[k])
                   for k, v in _critic_state(clone).items())
    # the observation statistics stay those the clone was fitted with
    first = load_vecnormalize_stats(out / "pool" / "snapshot_0.pkl").obs_rms
    last = load_vecnormalize_stats(out / "vecnormalize.pkl").obs_rms
    assert np.allclose(first.mean, last.mean, rtol=0, atol=1e-6)
    assert np.allclose(first.var, last.var, rtol=1e-6, atol=1e-9)


def test_a_run_folder_as_warm_start_copies_its_policy(warm_run, tmp_path):
    source, _ = warm_run
    out = tmp_path / "run"
    run = fit.train(out, timesteps=0, n_envs=2, join_every=1, seed=1, n_steps=32,
                         points_to_win=1, normalize=True, warm_start=str(source),
                         log_std_init=-1.0)
    assert run["warm_start"]["from"] == str(source)
    assert run["warm_start"]["run_warm_start"]["source"] == "computer"
    copied = PPO.load(str(out / "model.zip"), device="cpu")
    original = PPO.load(str(source / "model.zip"), device="cpu")
    a, b = _actor_state(copied), _actor_state(original)
    assert np.allclose(a["log_std"], -1.0)
    assert all(np.array_equal(a[k], b[k]) for k in a if k != "log_std")
    # a net arch that does not match fails and removes the folder it made
    bad = tmp_path / "bad"
    with pytest.raises(ValueError, match="--warm-start"):
        fit.train(bad, timesteps=0, n_envs=2, join_every=1, seed=1, normalize=True,
                       warm_start=str(source), net_arch=(32,))
    assert not bad.exists()


def test_the_anchor_pulls_the_actor_toward_the_computer_on_the_remembered_rollout():
    expert = players.computer_for(players.ENV_ID, env_kwargs={"points_to_win": 1})
    obs, labels = warmstart.collect(ENV, expert, 2000, 8, seed=3,
                                    env_kwargs={"points_to_win": 1})
    model, env = _policy_model()
    warmstart.set_obs_statistics(env, obs)
    anchor = warmstart.ComputerAnchor(model.policy, env, expert, steps=60, lr=1e-3,
                                      batch_size=256, samples=1000)
    assert np.isnan(anchor.fit())  # nothing remembered yet
    anchor.remember(warmstart.normalized(env, obs).reshape(250, 8, 24))
    assert anchor.obs.shape == (1000, 24)
    # the labels are the computer's actions at the raw observations behind the normalized ones
    row = np.flatnonzero((np.abs(obs - env.unnormalize_obs(anchor.obs[0])) < 1e-3).all(axis=1))
    assert row.size and np.allclose(anchor.labels[0], labels[row[0]], atol=1e-3)
    before = anchor.fit()
    after = warmstart.clone_mse(model.policy, anchor.obs, anchor.labels)
    assert after < 0.5 * before, (before, after)


def test_collect_against_the_clone_itself_and_bad_other_players():
    expert = players.computer_for(players.ENV_ID, env_kwargs={"points_to_win": 1})
    seen = []

    def actor(obs: np.ndarray) -> np.ndarray:
        seen.append(obs.shape)
        return np.zeros((len(obs), 4), dtype=np.float32)

    obs, labels = warmstart.collect(ENV, expert, 40, 4, seed=0, env_kwargs={"points_to_win": 1},
                                    actor=actor, other="self")
    assert obs.shape == (40, 24) and labels.shape == (40, 4)
    # the actor plays player 0 and, asked once a step for all envs, the other player
    assert seen.count((4, 24)) >= 2 * 10
    with pytest.raises(ValueError, match="actor"):
        warmstart.collect(ENV, expert, 40, 4, seed=0, other="self")
    with pytest.raises(ValueError, match="--bc-other-players"):
        warmstart.collect(ENV, expert, 40, 4, seed=0, other="mirror")


def test_parse_settings_reads_names_and_numbers_and_rejects_the_rest():
    assert players.parse_settings("max_send_speed=8.5, wait_x=-8") == {
        "max_send_speed": 8.5, "wait_x": -8.0}
    assert players.parse_settings("") == {}
    for bad in ("max_send_speed", "=3", "wait_x=far", "wait_x=nan"):
        with pytest.raises(ValueError, match="name=number"):
            players.parse_settings(bad)


def test_expert_settings_change_the_cloned_player_not_the_opponent(tmp_path, monkeypatch):
    seen = {}

    def fake_warm_start(model, vecnormalize, env_id, expert, **kwargs):
        seen["expert"] = expert
        raise RuntimeError("stop after the expert is chosen")

    real = BatchPoolOpponents

    def opponents(*args, **kwargs):
        seen["opponents"] = real(*args, **kwargs)
        return seen["opponents"]

    monkeypatch.setattr(warmstart, "warm_start", fake_warm_start)
    monkeypatch.setattr(fit, "BatchPoolOpponents", opponents)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="expert is chosen"):
        fit.train(out, timesteps=0, n_envs=2, join_every=1, seed=0, computer_share=1.0,
                       warm_start="computer", expert_settings={"max_send_speed": 8.5})
    assert not out.exists()  # the failed start leaves nothing behind
    assert seen["expert"].max_send_speed == 8.5
    assert seen["opponents"].computer.max_send_speed == 10.0  # the default computer


@pytest.mark.parametrize("kwargs, match", [
    ({"expert_settings": {"max_speed": 8.0}, "warm_start": "computer"}, "no such setting"),
    ({"expert_settings": {"max_send_speed": 8.0}}, "needs --warm-start computer"),
])
def test_bad_expert_settings_raise_and_leave_no_folder(tmp_path, kwargs, match):
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=match):
        fit.train(out, timesteps=0, n_envs=2, join_every=1, seed=0, **kwargs)
    assert not out.exists()


def test_the_computer_table_with_player_0_settings_and_its_flags(capsys):
    results = matches.computer(serves=1, player0_settings={"max_send_speed": 8.5})
    assert len(results) == 2 and capsys.readouterr().out.count("| player ") == 2
    with pytest.raises(ValueError, match="--player0-settings"):
        matches.computer(serves=1, player0_settings={"max_speed": 8.5})
    with pytest.raises(SystemExit):
        cli.main(["selfplay", "computer", "--player0-settings", "max_send_speed"])
