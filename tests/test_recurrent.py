"""The recurrent policy (``--algo ppo_lstm``, sb3-contrib's RecurrentPPO): its torch
controller, its portable numpy LSTM and its run.

The portable tests are physics-free: observation sequences drawn at random, cut into
episodes, with the torch model's ``predict`` (its ``episode_start`` flags) as reference.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import torch  # noqa: E402
from sb3_contrib import RecurrentPPO  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from drubble_gym.controllers import PolicyController, PortablePolicy  # noqa: E402
from drubble_gym.controllers.portable import (  # noqa: E402
    FORMAT_VERSION,
    Layer,
    LSTMLayer,
    PolicySpec,
    load_spec,
    save_spec,
)
from drubble_gym.controllers.run_files import algorithm_class, run_algorithm  # noqa: E402
from train.policies import export  # noqa: E402

ATOL = 1e-6
OBS_LOW = np.array([-5.0, 0.0, 0.5, -1.0, -8.0, -8.0, -4.0, -10.0])


class Box8(gym.Env):
    """An env of Drubble-v0's spaces that is never stepped: the models' spaces only."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (8,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)


def _model(hidden: int = 16, layers: int = 1, seed: int = 0) -> RecurrentPPO:
    """A RecurrentPPO with random weights of a trained policy's scale (actions that fill
    the range, some clipped) and a state that matters."""
    model = RecurrentPPO("MlpLstmPolicy", Box8(), device="cpu", seed=seed,
                         policy_kwargs={"lstm_hidden_size": hidden, "n_lstm_layers": layers,
                                        "net_arch": {"pi": [32], "vf": [16]}})
    torch.manual_seed(seed)
    with torch.no_grad():
        for p in model.policy.parameters():
            if p.ndim == 2:
                p.normal_(0.0, 1.5 / np.sqrt(p.shape[1]))
            else:
                p.normal_(0.0, 0.2)
    return model


def _episodes(n_episodes: int = 4, length: int = 200, seed: int = 0) -> list[np.ndarray]:
    """Random observation sequences: a slow random walk plus noise, in SI-like units."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_episodes):
        walk = np.cumsum(rng.normal(0.0, 0.05, (length, 8)), axis=0)
        out.append((walk + rng.normal(0.0, 0.3, (length, 8))).astype(np.float32))
    return out


def _vecnormalize(obs: np.ndarray) -> VecNormalize:
    vn = VecNormalize(DummyVecEnv([Box8]), norm_reward=False, training=False)
    vn.obs_rms.mean = obs.mean(axis=0).astype(np.float64)
    vn.obs_rms.var = obs.var(axis=0).astype(np.float64)
    vn.obs_rms.var[0] /= 8.0**2  # the first entry's spread shrunk: the clip at 10 acts
    return vn


def _predicted(model, episodes, vn=None) -> np.ndarray:
    """``model.predict``'s deterministic actions, the state carried within an episode and
    started from zeros at each episode's start (``episode_start``), as in training."""
    actions, state = [], None
    for ep in episodes:
        for k, obs in enumerate(ep):
            u = obs if vn is None else vn.normalize_obs(obs).astype(np.float32)
            a, state = model.predict(u[None], state=state, episode_start=np.array([k == 0]),
                                     deterministic=True)
            actions.append(a[0])
    return np.asarray(actions)


def _played(policy, episodes) -> np.ndarray:
    actions = []
    for ep in episodes:
        policy.reset()
        actions += [policy.act(obs) for obs in ep]
    return np.asarray(actions)


@pytest.fixture(scope="module")
def episodes() -> list[np.ndarray]:
    return _episodes()


# ------------------------------------------------------------------------------ registry


def test_ppo_lstm_is_recurrent_ppo_in_the_one_registry():
    from train.sb3.checkpoints import algo_class
    from train.sb3.config import ALGOS, default_config

    assert "ppo_lstm" in ALGOS and algo_class("ppo_lstm") is RecurrentPPO
    assert algorithm_class("RecurrentPPO") is RecurrentPPO
    assert default_config("ppo_lstm").name == "ppo_lstm.yml"
    with pytest.raises(ValueError, match="unknown algorithm 'lstm'"):
        algorithm_class("lstm")
    # run.json's algo: the registry's name, a self-play run's class name, or none (ppo)
    assert [run_algorithm(r) for r in ({"algo": "ppo_lstm"}, {"algo": "PPO"}, {})] == [
        "ppo_lstm", "ppo", "ppo"]
    with pytest.raises(ValueError, match="unknown algorithm 'dqn'"):
        run_algorithm({"algo": "dqn"})


def test_the_robust_entry_has_ppos_robust_ranges():
    from train.sb3.config import default_config, entry_key, load_hyperparams

    ppo, _ = load_hyperparams(entry_key("Drubble-v0", "robust"), default_config("ppo"))
    lstm, found = load_hyperparams(entry_key("Drubble-v0", "robust"), default_config("ppo_lstm"))
    assert found and lstm["policy"] == "MlpLstmPolicy" and lstm["vec_env"] == "native"
    assert lstm["env_kwargs"] == ppo["env_kwargs"] and lstm["seed"] == ppo["seed"]


def test_the_mirror_symmetric_policy_is_refused_for_ppo_lstm():
    from train.sb3.fit import policy_for

    with pytest.raises(ValueError, match="for PPO and A2C, not ppo_lstm"):
        policy_for({"policy": "MirrorSymmetricPolicy"}, "ppo_lstm", None, {})


# ------------------------------------------------------------------------------ torch


def test_the_torch_controller_carries_its_state_and_reset_clears_it(episodes):
    model = _model()
    controller = PolicyController(model)
    assert controller.recurrent
    np.testing.assert_array_equal(_played(controller, episodes), _predicted(model, episodes))
    controller.reset()
    obs = episodes[0][0]
    first, second = controller.act(obs), controller.act(obs)
    assert np.abs(first - second).max() > 1e-3  # the same observation, another state
    controller.reset()
    np.testing.assert_array_equal(controller.act(obs), first)
    with pytest.raises(ValueError, match="one env's observation"):
        controller.act(np.zeros((2, 8), dtype=np.float32))


# ------------------------------------------------------------------------------ portable


@pytest.mark.parametrize("layers", [1, 2])
def test_the_portable_lstm_matches_torch_over_whole_episodes(tmp_path, episodes, layers):
    model = _model(layers=layers)
    vn = _vecnormalize(np.concatenate(episodes))
    assert (np.abs(vn.normalize_obs(np.concatenate(episodes))) >= 10.0).any()  # the clip acts
    path = save_spec(export.sb3_spec(model, vn, env_id="Drubble-v0"), tmp_path / "p.npz")
    portable = PortablePolicy.load(path)
    assert len(portable.spec.lstm) == layers and not portable.acts_on_batches
    expected = _predicted(model, episodes, vn)
    got = _played(portable, episodes)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=0, atol=ATOL)
    # not trivially equal: actions vary, some clipped and some inside the bound
    inside = np.abs(expected) < 0.999
    assert np.std(expected) > 0.1 and 0.05 < inside.mean() < 0.995
    np.testing.assert_allclose(_played(PolicyController(model, vn), episodes), expected,
                               rtol=0, atol=0)


def test_the_portable_lstm_is_deterministic_and_reset_clears_its_state(episodes):
    spec = export.sb3_spec(_model(seed=3), env_id="Drubble-v0")
    a, b = PortablePolicy(spec), PortablePolicy(spec)
    first = _played(a, episodes)
    np.testing.assert_array_equal(first, _played(b, episodes))
    np.testing.assert_array_equal(first, _played(a, episodes))  # again, after its resets
    a.reset()
    assert all(not h.any() and not c.any() for h, c in a.state)
    obs = episodes[1][0]
    one = a.act(obs)
    assert any(h.any() for h, _ in a.state)
    assert np.abs(a.act(obs) - one).max() > 1e-3  # the state carries
    a.reset()
    np.testing.assert_array_equal(a.act(obs), one)


def test_a_bad_observation_is_refused_and_leaves_the_state_as_it_was(episodes):
    policy = PortablePolicy(export.sb3_spec(_model(), env_id="Drubble-v0"))
    policy.reset()
    for obs in episodes[0][:5]:
        policy.act(obs)
    before = policy.state
    for bad in (np.zeros(7), np.zeros((3, 8))):
        with pytest.raises(ValueError, match="one observation of shape"):
            policy.act(bad)
    with pytest.raises(ValueError, match="not finite"):
        policy.act(np.full(8, np.nan))
    with pytest.raises(ValueError, match="LSTM layers acts on one env's observation"):
        policy.act_batch(np.zeros((3, 8)))
    for (h0, c0), (h1, c1) in zip(before, policy.state):
        np.testing.assert_array_equal(h0, h1)
        np.testing.assert_array_equal(c0, c1)


def _lstm_spec(**kwargs) -> PolicySpec:
    rng = np.random.default_rng(0)
    base = {"env_id": "Drubble-v0", "observation_low": -np.ones(3),
            "observation_high": np.ones(3), "action_low": -np.ones(2),
            "action_high": np.ones(2),
            "lstm": [LSTMLayer(rng.normal(size=(16, 3)), rng.normal(size=(16, 4)),
                               rng.normal(size=16), rng.normal(size=16))],
            "layers": [Layer(rng.normal(size=(2, 4)), rng.normal(size=2))]}
    return PolicySpec(**{**base, **kwargs})


@pytest.mark.parametrize("change, match", [
    ({"lstm": [LSTMLayer(np.ones((16, 5)), np.ones((16, 4)), np.ones(16), np.ones(16))]},
     "LSTM layer 0 takes 5 inputs, the one before gives 3"),
    ({"layers": [Layer(np.ones((2, 3)), np.ones(2))]}, "layer 0 takes 3 inputs"),
    ({"lstm": [Layer(np.ones((4, 3)), np.ones(4))]}, "list of LSTMLayer"),
])
def test_a_recurrent_spec_that_does_not_fit_together_is_refused(change, match):
    with pytest.raises(ValueError, match=match):
        _lstm_spec(**change)


def test_an_lstm_layer_of_the_wrong_shape_or_a_mirror_with_an_lstm_is_refused():
    with pytest.raises(ValueError, match=r"weight_ih must be \(4 n, in\)"):
        LSTMLayer(np.ones((6, 3)), np.ones((6, 1)), np.ones(6), np.ones(6))
    with pytest.raises(ValueError, match="weight_hh must have shape"):
        LSTMLayer(np.ones((8, 3)), np.ones((8, 3)), np.ones(8), np.ones(8))
    with pytest.raises(ValueError, match="non-finite"):
        LSTMLayer(np.ones((8, 3)), np.full((8, 2), np.inf), np.ones(8), np.ones(8))
    from drubble_gym.controllers.portable import Mirror

    mirror = Mirror(np.eye(3), np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match="does not combine with LSTM layers"):
        _lstm_spec(mirror=mirror)


def test_a_recurrent_file_is_version_2_and_a_version_1_file_with_an_lstm_is_refused(tmp_path):
    spec = _lstm_spec()
    path = save_spec(spec, tmp_path / "p.npz")
    arrays = dict(np.load(path))
    meta = json.loads(str(arrays["metadata"][()]))
    assert meta["format_version"] == FORMAT_VERSION == 2 and meta["lstm"] == [
        {"hidden_size": 4}]
    loaded = load_spec(path)
    np.testing.assert_array_equal(loaded.lstm[0].weight_hh, spec.lstm[0].weight_hh)
    np.savez(path, **{**arrays, "metadata": np.array(json.dumps(
        {**meta, "format_version": 1}))})
    with pytest.raises(ValueError, match="LSTM layers in a file of format version 1"):
        load_spec(path)
    del arrays["lstm_0_bias_hh"]
    np.savez(path, **{**arrays, "metadata": np.array(json.dumps(meta))})
    with pytest.raises(ValueError, match="lstm_0_bias_hh"):
        load_spec(path)
    plain = _lstm_spec(lstm=[], layers=[Layer(np.ones((2, 3)), np.zeros(2))])
    assert json.loads(str(plain.arrays()["metadata"][()]))["format_version"] == 1


def test_the_export_check_carries_each_state_and_refuses_a_policy_without_one(episodes):
    """Each side keeps its own state from each start: the exported policy agrees with its
    controller; a controller that forgets its state at every step does not."""
    model = _model()
    spec = export.sb3_spec(model, env_id="Drubble-v0")
    obs = np.concatenate(episodes)
    starts = np.cumsum([0] + [len(e) for e in episodes[:-1]])
    controller = PolicyController(model)
    assert export.largest_difference(spec, controller, obs, starts) <= ATOL

    class Forgetful:
        def reset(self):
            controller.reset()

        def act(self, o):
            controller.reset()
            return controller.act(o)

    assert export.largest_difference(spec, Forgetful(), obs, starts) > 1e-2


# ------------------------------------------------------------------------------ the run


REPO = Path(__file__).resolve().parents[1]
#: plays seeds 0..2 with a run's policy; prints its kind, the returns and whether
#: sb3-contrib was blocked
PLAY = """
import json, sys
import gymnasium as gym
from drubble_gym.benchmark.runner import run_episode
from drubble_gym.controllers import PolicyController
try:
    import sb3_contrib  # noqa: F401
    blocked = False
except ImportError:
    blocked = True
policy = PolicyController.from_run(sys.argv[1])
env = gym.make("Drubble-v0")
returns = [run_episode(env, policy, seed=s)["return"] for s in range(3)]
print(json.dumps({"kind": type(policy).__name__, "returns": returns, "blocked": blocked}))
"""


def _lstm_run(out, *extra: str) -> int:
    from train import cli

    return cli.main(["--algo", "ppo_lstm", "--out", str(out), "--timesteps", "1024",
                     "--n-envs", "4", "--hyperparams", "n_steps=128", "batch_size=128",
                     "n_epochs=1", "eval_freq=512", "checkpoint_freq=512",
                     "n_eval_episodes=2", "benchmark_eval_episodes=2",
                     "policy_kwargs={lstm_hidden_size: 8, net_arch: {pi: [8], vf: [8]}}",
                     *extra, "--no-progress", "--video-steps", "0", "--final-eval-seeds", "3"])


def test_a_recurrent_run_trains_resumes_exports_and_plays_its_final_evaluation(tmp_path):
    """python -m train --algo ppo_lstm on the native vector env: its final evaluation (the
    torch controller, its state reset per episode) is what the run's torch and portable
    policies play from plain envs; a resumed run continues from its checkpoint."""
    from drubble_gym.benchmark.runner import run_episode
    from train.policies.load import load_run_policy

    out = tmp_path / "run"
    assert _lstm_run(out) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["algo"] == "ppo_lstm" and run["timesteps_done"] == 1024
    assert (out / "checkpoints" / "ppo_lstm_1024_steps.zip").is_file()
    final = json.loads((out / "final_eval.json").read_text())["returns"]
    torch_policy, portable = load_run_policy(out), PolicyController.from_run(out)
    assert torch_policy.recurrent and isinstance(portable, PortablePolicy)
    assert portable.spec.lstm and portable.spec.provenance["check"]["episodes"] == 2
    env = gym.make("Drubble-v0")
    played = [run_episode(env, torch_policy, seed=s)["return"] for s in range(3)]
    np.testing.assert_allclose(played, final, rtol=0, atol=1e-9)
    exported = [run_episode(env, portable, seed=s)["return"] for s in range(3)]
    np.testing.assert_allclose(exported, final, rtol=0, atol=1e-3)
    # the export plays with numpy alone: train, torch, SB3 and sb3-contrib unimportable
    import os
    import subprocess
    import sys

    from blocked_imports import BLOCKED

    script = BLOCKED.replace('"ray"}', '"ray", "sb3_contrib"}') + PLAY
    done = subprocess.run([sys.executable, "-c", script, str(out)], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    played = json.loads(done.stdout.strip().splitlines()[-1])
    assert played["kind"] == "PortablePolicy" and played["blocked"]
    np.testing.assert_allclose(played["returns"], exported, rtol=0, atol=0)
    # the protocol benchmark's --policy: the portable export, else the run's torch model
    from drubble_gym.benchmark.cli import policy_factory

    assert isinstance(policy_factory(str(out))(env), PortablePolicy)
    (out / "policy.npz").unlink()
    from_torch = policy_factory(str(out))(env)
    assert isinstance(from_torch, PolicyController) and from_torch.recurrent
    benchmarked = [run_episode(env, from_torch, seed=s)["return"] for s in range(3)]
    np.testing.assert_allclose(benchmarked, final, rtol=0, atol=1e-9)
    from train import cli

    assert cli.main(["--resume", str(out), "--timesteps", "2048", "--no-progress",
                     "--video-steps", "0", "--final-eval-seeds", "3"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["timesteps_done"] == 2048 and run["segments"] == 2
