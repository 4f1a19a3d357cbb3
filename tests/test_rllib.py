"""The RLlib backend: a short local training run, resume, checkpoints as controllers."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("ray.rllib", reason="ray[rllib] is not installed (pip install -e '.[rllib]')")

from train import cli  # noqa: E402
from train.rllib import backend as rb  # noqa: E402

TINY = ["train_batch_size=400", "minibatch_size=100", "num_epochs=2", "checkpoint_every=1",
        "module={pi: [16, 16], vf: [16, 16], log_std_init: -1.0}", "num_envs_per_env_runner=4",
        "benchmark_eval_episodes=4"]


def read_progress(run):
    with open(run / "progress.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """Two iterations of 400 env steps with one remote EnvRunner, then resumed for one more."""
    out = tmp_path_factory.mktemp("rllib") / "run"
    status = cli.main(["--backend", "rllib", "--env", "Drubble-v0", "--out", str(out),
                       "--timesteps", "800",
                      "--num-env-runners", "1", "--final-eval-seeds", "3",
                      "--hyperparams", *TINY])
    assert status == 0
    first = {
        "progress": read_progress(out),
        "final_eval": json.loads((out / "final_eval.json").read_text()),
        "latest": rb.latest_checkpoint(out).name,
    }
    status = cli.main(["--backend", "rllib", "--resume", str(out), "--timesteps", "1200",
                       "--final-eval-seeds", "2"])
    assert status == 0
    return out, first


def test_training_writes_the_run(run_dir):
    out, first = run_dir
    assert [int(r["env_steps"]) for r in first["progress"]] == [400, 800]
    assert first["latest"] == "iter_000002"
    ev = first["final_eval"]
    assert ev["n"] == 3 and len(ev["returns"]) == 3 and ev["seeds"] == [0, 2]
    assert all(np.isfinite(ev["returns"]))
    # LQR holds the seat near the target: close to the 500 maximum on every start
    assert ev["lqr_mean"] > 400
    assert (out / "learning_curve.png").stat().st_size > 1000
    run = json.loads((out / "run.json").read_text())
    assert run["backend"] == "rllib" and run["env_id"] == "Drubble-v0"


def test_resume_continues_the_counters(run_dir):
    out, _ = run_dir
    rows = read_progress(out)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert [int(r["env_steps"]) for r in rows] == [400, 800, 1200]
    assert rb.latest_checkpoint(out).name == "iter_000003"
    assert rb.checkpoint_progress(rb.latest_checkpoint(out)) == {"iteration": 3,
                                                                 "env_steps": 1200}
    # only the newest checkpoints are kept, and no temporary folder is left behind
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == ["iter_000002", "iter_000003", "latest"]
    run = json.loads((out / "run.json").read_text())
    assert run["env_steps"] == 1200 and run["hyperparams"]["module"]["pi"] == [16, 16]
    with open(out / rb.EVALUATIONS, newline="") as f:
        evaluations = list(csv.DictReader(f))
    # one row a checkpoint, on the benchmark seeds 0..3, on the training clock
    assert [int(r["env_steps"]) for r in evaluations] == [400, 800, 1200]
    assert all(np.isfinite(float(r["mean"])) for r in evaluations)
    assert float(evaluations[1]["time_s"]) == float(rows[1]["time_s"])


def test_the_run_exports_a_portable_policy_acting_as_the_checkpoint(run_dir):
    from drubble_gym.controllers.portable import PortablePolicy

    out, _ = run_dir
    ctrl = rb.RLlibController.from_checkpoint(out)
    policy = PortablePolicy.load(out / "policy.npz")
    env = rb.create_env({"env_id": "Drubble-v0"})
    obs, _ = env.reset(seed=5)
    for _ in range(50):
        action = ctrl.act(obs)
        np.testing.assert_allclose(policy.act(obs), action, atol=1e-6)
        obs, *_ = env.step(action)
    assert np.isclose(rb.seed_returns("Drubble-v0", ctrl, [0, 1])[1],
                      rb.evaluate_controller("Drubble-v0", ctrl, [1], compare_lqr=False)["mean"])


def test_resume_with_nothing_to_train_keeps_the_checkpoint(run_dir):
    out, _ = run_dir
    before = rb.latest_checkpoint(out)
    inode = (before / "drubble_progress.json").stat().st_ino
    assert cli.main(["--backend", "rllib", "--resume", str(out), "--timesteps", "1200",
                     "--final-eval-seeds", "0"]) == 0
    after = rb.latest_checkpoint(out)
    assert after == before and (after / "drubble_progress.json").stat().st_ino == inode
    assert len(read_progress(out)) == 3


def test_controller_matches_rllib_inference_pipeline(run_dir):
    """RLlibController's action equals what RLlib's own connectors + module give (explore=False)."""
    import gymnasium as gym
    import torch
    from ray.rllib.connectors.env_to_module import EnvToModulePipeline, MeanStdFilter
    from ray.rllib.connectors.module_to_env import ModuleToEnvPipeline
    from ray.rllib.core import Columns
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode

    out, _ = run_dir
    ctrl = rb.RLlibController.from_checkpoint(out)
    assert ctrl.obs_mean is not None and ctrl.obs_mean.shape == (8,)
    assert np.all(ctrl.obs_std > 0)
    ckpt = rb.latest_checkpoint(out)
    env_to_module = EnvToModulePipeline.from_checkpoint(
        str(ckpt / "env_runner" / "env_to_module_connector"))
    for connector in env_to_module.connectors:
        if isinstance(connector, MeanStdFilter):
            connector._update_stats = False  # inference: do not push the test's observation
    module_to_env = ModuleToEnvPipeline.from_checkpoint(
        str(ckpt / "env_runner" / "module_to_env_connector"))
    env = rb.create_env({"env_id": "Drubble-v0"})
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        episode = SingleAgentEpisode(observations=[obs], observation_space=env.observation_space,
                                     action_space=env.action_space)
        shared = {}
        batch = env_to_module(episodes=[episode], rl_module=ctrl.module, explore=False,
                              shared_data=shared)
        with torch.no_grad():
            module_out = ctrl.module.forward_inference(batch)
        to_env = module_to_env(batch=module_out, episodes=[episode], rl_module=ctrl.module,
                               explore=False, shared_data=shared)
        expected = np.asarray(to_env[Columns.ACTIONS_FOR_ENV][0], dtype=np.float32)
        action = ctrl.act(obs)
        assert action.dtype == np.float32 and action.shape == (4,)
        assert gym.spaces.Box(-1.0, 1.0, (4,)).contains(action)
        np.testing.assert_allclose(action, expected, atol=1e-5)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.act(obs), ctrl.act(obs))  # deterministic


def test_workers_load_numba_kernels_from_cache():
    import ray

    rb.warm_numba_cache("DrubbleJuggle-v0")
    rb.init_ray(None, 2)
    try:
        @ray.remote(num_cpus=1)
        def step_in_worker(env_id):
            env = rb.create_env({"env_id": env_id})
            env.reset(seed=0)
            env.step(env.action_space.sample())
            return rb.numba_cache_stats()

        stats = ray.get(step_in_worker.remote("DrubbleJuggle-v0"))
    finally:
        ray.shutdown()
    assert stats["misses"] == 0, stats
    assert stats["hits"] > 0, stats


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="unknown env id"):
        cli.main(["--backend", "rllib", "--env", "Drubbel-v0", "--out", str(tmp_path / "x")])
    with pytest.raises(ValueError, match="unknown RLlib hyperparameters"):
        rb.hyperparams_for("Drubble-v0", overrides={"n_steps": 64})
    with pytest.raises(ValueError, match="minibatch_size"):
        rb.hyperparams_for("Drubble-v0", overrides={"train_batch_size": 100})
    with pytest.raises(ValueError, match="num_epochs must be an integer >= 1"):
        rb.hyperparams_for("Drubble-v0", overrides={"num_epochs": 0})
    with pytest.raises(ValueError, match="unknown module keys"):
        rb.hyperparams_for("Drubble-v0", overrides={"module": {"pi": [8], "net": [8]}})
    with pytest.raises(ValueError, match="positive layer sizes"):
        rb.hyperparams_for("Drubble-v0", overrides={"module": {"pi": [8, 0]}})
    with pytest.raises(ValueError, match="set module=null"):
        rb.hyperparams_for("Drubble-v0", overrides={"fcnet_hiddens": [8]})
    assert rb.hyperparams_for("Drubble-v0", overrides={"module": None,
                                                       "fcnet_hiddens": [8]})["module"] is None
    with pytest.raises(ValueError, match="lin_<x> needs a positive number"):
        rb.hyperparams_for("Drubble-v0", overrides={"lr": "lin_fast"})
    with pytest.raises(ValueError, match="vec_env must be one of"):
        rb.hyperparams_for("Drubble-v0", overrides={"vec_env": "subproc"})
    with pytest.raises(ValueError, match="has no entry 'Drubble-v0/nope'"):
        rb.hyperparams_for("Drubble-v0", entry="nope")
    other = tmp_path / "not_a_run"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(SystemExit, match="is not a training run; refusing to overwrite"):
        cli.main(["--backend", "rllib", "--out", str(other), "--overwrite"])
    assert (other / "notes.txt").read_text() == "keep me"
    with pytest.raises(SystemExit, match="not an RLlib run"):
        cli.main(["--backend", "rllib", "--resume", str(other)])
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        rb.RLlibController.from_checkpoint(tmp_path / "missing")
    with pytest.raises(SystemExit, match="num-envs-per-env-runner"):
        cli.main(["--backend", "rllib", "--num-envs-per-env-runner", "0"])


def test_juggle_config_and_env_creator():
    cfg = rb.hyperparams_for("DrubbleJuggle-v0")
    assert cfg["env_kwargs"] == {"shaping": True}
    env = rb.create_env({"env_id": "DrubbleJuggle-v0", "env_kwargs": cfg["env_kwargs"]})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    config = rb.build_config("DrubbleJuggle-v0", cfg, seed=1, num_env_runners=2,
                             num_envs_per_env_runner=4)
    assert config.num_env_runners == 2 and config.num_envs_per_env_runner == 4
    assert config.env_config == {"env_id": "DrubbleJuggle-v0", "env_kwargs": {"shaping": True}}
    assert config.train_batch_size_per_learner == cfg["train_batch_size"]


def test_a_run_that_fails_to_start_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(SystemExit, match="did not start"):
        cli.main(["--backend", "rllib", "--env", "Drubble-v0", "--out", str(out),
                  "--final-eval-seeds", "0", "--hyperparams", *TINY,
                  "env_kwargs={no_such_keyword: 1}"])
    assert not out.exists()


def test_learning_rate_schedules():
    assert rb.learning_rate("lin_1e-3", 1000) == [[0, 1e-3], [1000, 0.0]]
    assert rb.learning_rate(3e-4, 1000) == 3e-4
    with pytest.raises(ValueError, match="positive number"):
        rb.learning_rate(-1.0, 1000)


def test_separate_mlp_module_is_sb3s_mlp_policy():
    import gymnasium as gym
    import torch
    from ray.rllib.core import Columns

    from train.rllib.modules import SeparateMLPModule

    module = SeparateMLPModule(
        observation_space=gym.spaces.Box(-1, 1, (8,)), action_space=gym.spaces.Box(-1, 1, (4,)),
        model_config={"pi": [32, 16], "vf": [64], "log_std_init": -1.5})
    sizes = [m.out_features for m in module.pi if isinstance(m, torch.nn.Linear)]
    assert sizes == [32, 16, 4]
    assert [m.out_features for m in module.vf if isinstance(m, torch.nn.Linear)] == [64, 1]
    # SB3's orthogonal initialization: the action mean's layer at gain 0.01, zero biases
    last = module.pi[-1].weight.detach()
    assert torch.allclose(last @ last.T, 1e-4 * torch.eye(4), atol=1e-9)
    assert all(float(m.bias.detach().abs().max()) == 0.0 for m in module.pi
               if isinstance(m, torch.nn.Linear))
    obs = torch.randn(5, 8)
    out = module.forward_inference({Columns.OBS: obs})[Columns.ACTION_DIST_INPUTS]
    assert out.shape == (5, 8)
    assert torch.equal(out[:, 4:], torch.full((5, 4), -1.5))
    assert module.compute_values({Columns.OBS: obs}).shape == (5,)
    with pytest.raises(ValueError, match="flat Box"):
        SeparateMLPModule(observation_space=gym.spaces.Box(-1, 1, (2, 4)),
                          action_space=gym.spaces.Box(-1, 1, (4,)), model_config={})
