"""python -m train --algo / --residual / vec_env: native, and the time to the baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from train import cli  # noqa: E402
from train.evaluation import evaluate, report
from train.sb3 import callbacks, checkpoints, envs, fit
from train.sb3.config import action_noise, check_config, log_std_cap

QUIET = ["--no-progress", "--no-tensorboard", "--video-steps", "0", "--final-eval-seeds", "2"]
#: tiny settings every algorithm accepts (n_eval_episodes 2: evaluations cost 2 episodes)
COMMON = ["eval_freq=128", "checkpoint_freq=128", "n_eval_episodes=2",
          "policy_kwargs={net_arch: [8, 8]}"]
TINY = {
    "ppo": ["n_steps=64", "batch_size=64", "n_epochs=1", "vec_env=native"],
    "a2c": ["n_steps=16", "vec_env=native"],
    "sac": ["learning_starts=64", "batch_size=32", "buffer_size=1000", "gradient_steps=1"],
    "td3": ["learning_starts=64", "batch_size=32", "buffer_size=1000"],
}


def _train(out, algo, timesteps=256, extra=(), hyperparams=()):
    return cli.main(["--algo", algo, "--out", str(out), "--timesteps", str(timesteps),
                       "--n-envs", "2", *QUIET, *extra,
                       "--hyperparams", *COMMON, *TINY[algo], *hyperparams])


@pytest.mark.parametrize("algo", ["ppo", "a2c", "sac", "td3"])
def test_each_algo_trains_checkpoints_and_evaluates(algo, tmp_path):
    import stable_baselines3

    out = tmp_path / algo
    assert _train(out, algo) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["algo"] == algo and run["residual"] is None and run["status"] == "done"
    assert run["hyperparams"]["vec_env"] == "native"  # sac/td3 from their files
    assert (out / "monitor" / "seg0" / "vector.monitor.csv").is_file()
    assert [n for n, _, _ in checkpoints.checkpoints(out)] == [128, 256]
    assert all(p.name.startswith(f"{algo}_") for _, p, _ in checkpoints.checkpoints(out))
    cls = getattr(stable_baselines3, algo.upper())
    assert cls.load(out / "model.zip", device="cpu").num_timesteps == 256
    result = evaluate.evaluate_run(out, seeds=range(2))
    assert np.isfinite(result["mean"]) and result["n"] == 2
    final = json.loads((out / "final_eval.json").read_text())
    assert final["mean"] == pytest.approx(result["mean"])
    # a tiny run does not reach LQR: the keys are there and null
    assert final["time_to_baseline_s"] is None and final["timesteps_to_baseline"] is None
    data = np.load(out / "eval" / "evaluations.npz")
    assert list(data["timesteps"]) == [128, 256]
    wall = data["wall_s"]
    assert np.all(np.isfinite(wall)) and 0 < wall[0] < wall[1] <= run["elapsed_s"]


def test_off_policy_resume_uses_the_runs_algo(tmp_path):
    out = tmp_path / "td3"
    assert _train(out, "td3") == 0
    with pytest.raises(SystemExit, match="trained with --algo td3"):
        cli.main(["--resume", str(out), "--algo", "sac", *QUIET])
    assert cli.main(["--resume", str(out), "--timesteps", "384", *QUIET]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["timesteps_done"] == 384 and run["segments"] == 2
    assert [n for n, _, _ in checkpoints.checkpoints(out)][-1] == 384
    data = np.load(out / "eval" / "evaluations.npz")
    assert list(data["timesteps"]) == [128, 256, 384]
    assert np.all(np.diff(data["wall_s"]) > 0)  # the clock goes on across segments


def test_residual_run_acts_as_lqr_plus_the_model(tmp_path):
    import gymnasium as gym

    from drubble_gym.controllers import LQRController
    from train.policies.load import load_run_policy
    from train.profiles.episodes import run_episode
    from train.sb3.residual import ResidualLQRWrapper

    out = tmp_path / "res"
    assert _train(out, "ppo", extra=["--residual", "lqr", "--zero-action-head"]) == 0
    run = json.loads((out / "run.json").read_text())
    assert run["residual"] == "lqr" and run["zero_action_head"] is True
    policy = load_run_policy(out)
    env = gym.make("Drubble-v0")
    obs, _ = env.reset(seed=3)
    raw, _ = policy.model.predict(policy.normalize(obs), deterministic=True)
    lqr = LQRController.from_env(env).act(obs)
    assert np.allclose(policy.act(obs), np.clip(lqr + raw, -1.0, 1.0))
    # the policy on the plain env scores what the raw model scores on the residual env
    plain = run_episode(env, policy, seed=5)["return"]

    class Raw:
        def reset(self):
            pass

        def act(self, o):
            return policy.model.predict(policy.normalize(o), deterministic=True)[0]

    wrapped = run_episode(ResidualLQRWrapper(gym.make("Drubble-v0")), Raw(), seed=5)
    assert plain == pytest.approx(wrapped["return"], abs=1e-9)
    result = evaluate.evaluate_run(out, seeds=range(2), compare_baseline=True)
    assert result["baseline"] == "lqr" and np.isfinite(result["mean"])


def test_residual_needs_an_env_with_lqr(tmp_path, capsys):
    with pytest.raises(SystemExit, match="residual LQR needs a Drubble-v0 env"):
        cli.main(["--env", "Pendulum-v1", "--residual", "lqr", "--out", str(tmp_path / "p"),
                    "--timesteps", "64", *QUIET])
    assert not (tmp_path / "p").exists()


def test_native_evaluation_matches_the_one_env_evaluation():
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy

    cfg = {"n_eval_episodes": 4, "eval_seed_start": 1000, "env_kwargs": {}}
    single = envs.build_eval_env("Drubble-v0", {**cfg, "vec_env": "dummy"})
    native = envs.build_eval_env("Drubble-v0", {**cfg, "vec_env": "native"})
    model = PPO("MlpPolicy", single, seed=1, device="cpu", n_steps=64, batch_size=64,
                policy_kwargs={"net_arch": [8]})
    single.env_method("restart")
    native.seed(1000)
    r1, _ = evaluate_policy(model, single, n_eval_episodes=4, return_episode_rewards=True)
    r2, _ = evaluate_policy(model, native, n_eval_episodes=4, return_episode_rewards=True)
    assert sorted(r1) == pytest.approx(sorted(r2), abs=1e-4)
    assert len(set(np.round(r1, 3))) == 4  # four different starts, not one repeated


def test_benchmark_returns_are_in_seed_order():
    """Column i of benchmark_results is the episode from reset(seed=i), also when
    episodes end at different steps."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    venv = envs.build_benchmark_env("Drubble-v0", {"benchmark_eval_episodes": 4,
                                                   "vec_env": "native"})
    model = PPO("MlpPolicy", venv, seed=3, device="cpu", n_steps=64, batch_size=64,
                policy_kwargs={"net_arch": [8], "log_std_init": 0.0})
    with torch.no_grad():
        model.policy.action_net.bias.data[:] = 1.0  # full force: episodes end early
    got = callbacks.first_episode_returns(model, venv)
    env = gym.make("Drubble-v0")
    expected, lengths = [], []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        total, steps, done = 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, term, trunc, _ = env.step(action)
            total, steps, done = total + reward, steps + 1, term or trunc
        expected.append(total)
        lengths.append(steps)
    assert got == pytest.approx(expected, abs=1e-4)
    assert len(set(lengths)) > 1  # the episodes did end at different steps


def test_learning_curve_has_a_ceiling_panel_on_the_ceilings_seeds(tmp_path, monkeypatch):
    import matplotlib.figure

    from train.runs import curves as plots

    (tmp_path / "eval").mkdir()
    bench = np.full((2, 25), 450.0)
    bench[1, :20] = 460.0  # the ceiling's seeds 0..19: 460; the others stay at 450
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=[100, 200],
             results=[[400.0], [455.0]], ep_lengths=[[500]] * 2, wall_s=[10.0, 20.0],
             benchmark_results=bench)
    figures = []
    real = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda fig, *a, **k: (figures.append(fig), real(fig, *a, **k))[1])
    ceiling = {"mean": 465.9, "n": 20, "seeds": list(range(20)),
               "controllers": {"lqr": {"mean": 457.2}}}
    plots.learning_curve(tmp_path, tmp_path / "c.png", baseline=454.0, baseline_label="LQR",
                         benchmark_baseline=458.0, ceiling=ceiling)
    low = figures[0].axes[1]
    labels = low.get_legend_handles_labels()[1]
    assert "ceiling (trajectory optimization), 465.9" in labels and "LQR, 457.2" in labels
    policy = low.get_lines()[0]
    assert list(policy.get_ydata()) == [450.0, 460.0]  # the mean over seeds 0..19 only
    # without a ceiling, or with a ceiling on seeds the evaluations lack: one panel
    figures.clear()
    plots.learning_curve(tmp_path, tmp_path / "d.png", ceiling={**ceiling, "seeds": [30]})
    assert len(figures[0].axes) == 1


def test_time_to_baseline_is_the_first_evaluation_at_or_above_it(tmp_path):
    (tmp_path / "eval").mkdir()
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=[100, 200, 300, 400],
             results=[[400.0, 410.0], [445.0, 470.0], [459.0, 459.0], [470.0, 480.0]],
             ep_lengths=[[500, 500]] * 4, wall_s=[10.0, 20.0, 30.0, 40.0])
    got = report.time_to_baseline(tmp_path, 459.0)
    assert got == {"time_to_baseline_s": 30.0, "timesteps_to_baseline": 300}
    assert report.time_to_baseline(tmp_path, 500.0)["time_to_baseline_s"] is None
    assert report.time_to_baseline(tmp_path, None)["timesteps_to_baseline"] is None


def test_time_to_baseline_on_the_benchmark_seeds_reads_their_own_results(tmp_path):
    (tmp_path / "eval").mkdir()
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=[100, 200, 300],
             results=[[460.0], [470.0], [480.0]], ep_lengths=[[500]] * 3,
             wall_s=[10.0, 20.0, 30.0],
             benchmark_results=[[450.0, 452.0], [455.0, 457.0], [458.0, 458.5]])
    got = report.time_to_baseline(tmp_path, 458.0, "benchmark_results", "_on_benchmark_seeds")
    assert got == {"time_to_baseline_on_benchmark_seeds_s": 30.0,
                   "timesteps_to_baseline_on_benchmark_seeds": 300}
    # the evaluation seeds reach the same level at once: the two are kept apart
    assert report.time_to_baseline(tmp_path, 458.0)["time_to_baseline_s"] == 10.0
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=[100], results=[[460.0]],
             ep_lengths=[[500]], wall_s=[10.0])
    none = report.time_to_baseline(tmp_path, 1.0, "benchmark_results", "_on_benchmark_seeds")
    assert none["time_to_baseline_on_benchmark_seeds_s"] is None


def test_benchmark_seed_evaluations_and_the_time_profile_are_recorded(tmp_path):
    out = tmp_path / "b"
    assert _train(out, "ppo", hyperparams=["benchmark_eval_episodes=3"]) == 0
    data = np.load(out / "eval" / "evaluations.npz")
    assert data["benchmark_results"].shape == (2, 3)
    assert len(set(np.round(data["benchmark_results"][0], 6))) == 3  # three starts
    final = json.loads((out / "final_eval.json").read_text())
    assert final["time_to_baseline_on_benchmark_seeds_s"] is None  # a tiny run: not reached
    assert final["baseline_benchmark_seeds_return"] > 400  # LQR on seeds 0..2
    profile = final["profile"]
    assert set(profile) == {"rollout_s", "evaluation_s", "update_s"}
    assert all(v >= 0 for v in profile.values())
    assert 0 < sum(profile.values()) <= final["elapsed_s"]
    with pytest.raises(ValueError, match="benchmark_eval_episodes must be a non-negative"):
        check_config({"benchmark_eval_episodes": -1})


def test_learning_curve_marks_the_crossing(tmp_path, monkeypatch):
    import matplotlib.figure

    from train.runs import curves as plots

    (tmp_path / "eval").mkdir()
    np.savez(tmp_path / "eval" / "evaluations.npz", timesteps=[100, 200, 300],
             results=[[400.0], [470.0], [480.0]], ep_lengths=[[500]] * 3,
             wall_s=[10.0, 20.0, 30.0])
    figures = []
    real = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda fig, *a, **k: (figures.append(fig), real(fig, *a, **k))[1])
    plots.learning_curve(tmp_path, tmp_path / "c.png", baseline=458.0, baseline_label="LQR")
    assert (tmp_path / "c.png").is_file()
    ax = figures[0].axes[0]
    labels = ax.get_legend_handles_labels()[1]
    assert "LQR reached at 20 s (200 steps)" in labels, labels
    top = [c.get_xlabel() for c in ax.child_axes]
    assert top == ["wall-clock (s), interpolated between the evaluations"]


def test_action_noise_only_for_off_policy(tmp_path):
    noise = action_noise({"noise_type": "normal", "noise_std": 0.2}, 4)
    assert np.allclose(noise._sigma, 0.2) and noise._mu.shape == (4,)
    assert action_noise({}, 4) is None
    with pytest.raises(ValueError, match="noise_type must be one of"):
        check_config({"noise_type": "pink"})
    with pytest.raises(ValueError, match="noise_std must be a positive number"):
        check_config({"noise_std": -1})
    with pytest.raises(ValueError, match="vec_env must be one of dummy, subproc, native"):
        check_config({"vec_env": "ray"})
    with pytest.raises(SystemExit, match="noise_type is action noise for sac and td3"):
        _train(tmp_path / "n", "ppo", hyperparams=["noise_type=normal"])
    assert not (tmp_path / "n").exists()


def test_log_std_cap_schedule_and_its_bad_forms(tmp_path):
    cap = log_std_cap({"log_std_cap": [-1.0, -4.0]})
    assert cap(1.0) == -1.0 and cap(0.0) == -4.0 and cap(0.5) == pytest.approx(-2.5)
    assert log_std_cap({"log_std_cap": -2})(0.3) == -2.0
    assert log_std_cap({}) is None
    for bad in ("lin_-1", [-1.0], [-1.0, "a"], [float("nan"), -2.0], True):
        with pytest.raises(ValueError, match="log_std_cap must be"):
            check_config({"log_std_cap": bad})
    with pytest.raises(SystemExit, match="log_std_cap caps the Gaussian policy's log_std"):
        _train(tmp_path / "s", "sac", hyperparams=["log_std_cap=-2"])
    with pytest.raises(SystemExit, match="ppo with use_sde has none"):
        _train(tmp_path / "g", "ppo", hyperparams=["log_std_cap=-2", "use_sde=true"])
    assert not (tmp_path / "s").exists() and not (tmp_path / "g").exists()


def test_log_std_cap_clamps_the_policy_noise_before_each_rollout(tmp_path):
    import stable_baselines3

    # two rollouts of 128 samples in 256 steps: the second starts at progress 0.5, where
    # the cap [-1, -3] is -2; a learning rate of 1e-9 leaves the clamped value as it is
    out = tmp_path / "cap"
    assert _train(out, "ppo", hyperparams=["log_std_cap=[-1.0, -3.0]", "learning_rate=1e-9",
                                           "policy_kwargs={net_arch: [8, 8], log_std_init: 0.0}"]
                  ) == 0
    log_std = stable_baselines3.PPO.load(out / "model.zip").policy.log_std.detach().numpy()
    assert np.allclose(log_std, -2.0, atol=1e-6), log_std
    # without the cap the same run keeps its initial noise
    assert _train(tmp_path / "free", "ppo", hyperparams=[
        "learning_rate=1e-9", "policy_kwargs={net_arch: [8, 8], log_std_init: 0.0}"]) == 0
    free = stable_baselines3.PPO.load(tmp_path / "free" / "model.zip").policy.log_std
    assert np.allclose(free.detach().numpy(), 0.0, atol=1e-6)


def test_set_threads_sets_torch_and_numba():
    import numba
    import torch

    before = (torch.get_num_threads(), numba.get_num_threads())
    try:
        fit.set_threads(1, 1)
        assert torch.get_num_threads() == 1 and numba.get_num_threads() == 1
        fit.set_threads(1, 10_000)  # capped at what numba has
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
        numba.set_num_threads(1)
        fit.set_threads(1, 0)  # 0 leaves numba's setting alone
        assert numba.get_num_threads() == 1
    finally:
        torch.set_num_threads(before[0])
        numba.set_num_threads(before[1])
