"""Task profiles end to end: each registered drubble env trains, evaluates and
benchmarks against its own baseline; other Gymnasium ids train without one."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from train import cli
from train.evaluation import benchmark
from train.profiles import episodes as episode_loop
from train.profiles.envs import episode_length, make_env
from train.profiles.episodes import mean_return

ROOT = Path(__file__).resolve().parents[1]
#: env id -> (baseline controller, benchmark file name, figures reported by the evaluation)
DRUBBLE_ENVS = {
    "Drubble-v0": ("lqr", "benchmark", {"success", "rms", "settle"}),
    "DrubbleJuggle-v0": ("game_ai", "juggle_benchmark",
                         {"bounces", "distance", "max_height", "score"}),
}

HYPERPARAMS = ["n_steps=128", "batch_size=128", "n_epochs=1", "eval_freq=1024",
               "checkpoint_freq=1024", "n_eval_episodes=1", "policy_kwargs={net_arch: [8, 8]}"]
QUIET = ["--n-envs", "2", "--no-progress", "--no-tensorboard"]
TINY = [*QUIET, "--hyperparams", *HYPERPARAMS, "--video-steps", "10", "--final-eval-seeds", "2"]


def _csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("env_id", sorted(DRUBBLE_ENVS))
def test_each_drubble_env_trains_evaluates_and_benchmarks(env_id, tmp_path, capsys):
    baseline, benchmark_file, figures = DRUBBLE_ENVS[env_id]
    out = tmp_path / "run"
    assert cli.main(["--env", env_id, "--out", str(out), "--timesteps", "2048", *TINY]) == 0
    for name in ["run.json", "model.zip", "vecnormalize.pkl", "learning_curve.png",
                 "policy.gif", "final_eval.json"]:
        assert (out / name).is_file(), name
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["timesteps_done"] == 2048
    assert run["baseline"] == baseline
    assert np.isfinite(run["baseline_eval_seeds_return"])
    final = json.loads((out / "final_eval.json").read_text())
    assert final["baseline"] == baseline and final["n"] == 2
    assert np.isfinite(final["mean"]) and np.isfinite(final["baseline_mean"])
    assert set(final["figures"]) == figures == set(final["baseline_figures"])
    if env_id == "DrubbleJuggle-v0":  # the game's computer player keeps the ball up
        assert final["baseline_figures"]["bounces"] >= 5
        assert final["baseline_figures"]["bounces"] > final["figures"]["bounces"]
    else:  # LQR holds the seat
        assert final["baseline_figures"]["success"] == 1.0
        assert final["baseline_mean"] > final["mean"]
    # train.evaluate on the run, from the command line
    proc = subprocess.run([sys.executable, "-m", "train", "evaluate", str(out), "--seeds", "1",
                           "--json"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)
    assert printed["env_id"] == env_id and printed["baseline"] == baseline
    assert printed["returns"] == pytest.approx(final["returns"][:1])
    # the benchmark with the trained policy as a row
    bench = tmp_path / "bench"
    assert cli.main(["benchmark", "--env", env_id, "--seeds", "1", "--no-robustness", "--quiet",
                           "--controllers", baseline, "--policy", str(out),
                           "--out", str(bench)]) == 0
    rows = _csv(bench / f"{benchmark_file}.csv")
    assert [r["controller"] for r in rows] == [baseline, "policy"]
    assert all(r["condition"] == "nominal" for r in rows)


def test_a_gymnasium_id_without_a_profile_trains_with_no_baseline(tmp_path):
    out = tmp_path / "pendulum"
    assert cli.main(["--env", "Pendulum-v1", "--out", str(out), "--timesteps", "512",
                       "--n-envs", "2", "--hyperparams", "n_steps=128", "batch_size=64",
                       "eval_freq=512", "checkpoint_freq=512", "n_eval_episodes=1",
                       "--no-progress", "--no-tensorboard", "--video-steps", "0",
                       "--final-eval-seeds", "2"]) == 0
    final = json.loads((out / "final_eval.json").read_text())
    assert final["env_id"] == "Pendulum-v1" and final["baseline"] is None
    assert final["n"] == 2 and np.isfinite(final["mean"]) and final["mean"] < 0
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "done" and run["baseline_eval_seeds_return"] is None
    assert (out / "learning_curve.png").is_file()
    # the benchmark has nothing to compare it with, and says so
    with pytest.raises(SystemExit, match="no benchmark for Pendulum-v1.*Drubble-v0"):
        cli.main(["benchmark", "--env", "Pendulum-v1", "--seeds", "1", "--out",
                  str(tmp_path / "b")])


def test_profiles_come_from_the_registry_not_the_id_string():
    import gymnasium as gym

    from train.profiles import registry as tasks

    # one profile per registered drubble id; the single-player ones have the end-to-end test
    assert set(tasks.PROFILES) == {k for k in gym.registry if k.startswith("Drubble")}
    assert {k for k, p in tasks.PROFILES.items() if p.trainer == "sb3"} == set(DRUBBLE_ENVS)
    for env_id, matches in (("DrubbleVolley-v0", "volley"), ("DrubbleDouble-v0", "double")):
        profile = tasks.PROFILES[env_id]
        assert (profile.trainer, profile.matches, profile.baseline) == (
            "selfplay", matches, "game_ai")
        env = gym.make(env_id)
        assert type(profile.make_baseline(env)).__name__ in ("VolleyAIController",
                                                             "DoubleAIController")
        env.close()
    for env_id, (baseline, benchmark_file, figures) in DRUBBLE_ENVS.items():
        profile = tasks.PROFILES[env_id]
        assert (profile.baseline, profile.benchmark_file) == (baseline, benchmark_file)
        assert set(profile.eval_figures) == figures
    assert tasks.profile_for("Drubble-v0").baseline == "lqr"
    assert tasks.profile_for("DrubbleJuggle-v0").baseline == "game_ai"
    # an id that merely looks like a drubble id gets no drubble behaviour
    assert tasks.profile_for("MyDrubbleClone-v0") is tasks.GENERIC
    assert tasks.GENERIC.baseline is None and not tasks.GENERIC.benchmark


def test_episode_length_helper():
    env = make_env("Drubble-v0")
    assert episode_length(env) == 500
    easy = make_env("DrubbleJuggle-v0", difficulty="easy")
    assert episode_length(easy) == 3530  # the env's own minute, not the registry's 3000
    # the made env is not cut short by the registry's TimeLimit
    assert easy.spec.max_episode_steps in (None, 3530)
    pendulum = make_env("Pendulum-v1")
    assert episode_length(pendulum) == 200
    for e in (env, easy, pendulum):
        e.close()


def test_juggle_benchmark_takes_controllers_difficulty_and_no_robustness(tmp_path, capsys):
    out = tmp_path / "juggle"
    assert cli.main(["benchmark", "--env", "DrubbleJuggle-v0", "--seeds", "1", "--quiet",
                           "--controllers", "zero,game_ai", "--difficulty", "easy",
                           "--no-robustness", "--out", str(out)]) == 0
    rows = _csv(out / "juggle_benchmark.csv")
    assert [(r["condition"], r["controller"]) for r in rows] == [
        ("nominal", "zero"), ("nominal", "game_ai")]
    # easy: the game player plays the whole minute of the easy game (3530 steps)
    assert float(rows[1]["length_steps_mean"]) == 3530
    assert "difficulty=easy" in (out / "juggle_benchmark.md").read_text()
    with pytest.raises(SystemExit, match="unknown controller.*lqr.*game_ai"):
        cli.main(["benchmark", "--env", "DrubbleJuggle-v0", "--controllers", "lqr", "--seeds", "1",
                        "--out", str(out)])
    with pytest.raises(SystemExit, match="--difficulty does not apply to Drubble-v0"):
        cli.main(["benchmark", "--env", "Drubble-v0", "--difficulty", "easy", "--seeds", "1",
                        "--out", str(out)])


def test_one_episode_loop_and_one_writer_serve_both_benchmarks(tmp_path, monkeypatch):
    episodes, writes = [], []
    run_episode, write_csv = episode_loop.run_episode, benchmark.write_csv

    def counting_episode(env, *args, **kwargs):
        episodes.append(env.unwrapped.spec.id)
        return run_episode(env, *args, **kwargs)

    def counting_writer(rows, columns, path):
        writes.append(Path(path).name)
        return write_csv(rows, columns, path)

    monkeypatch.setattr(episode_loop, "run_episode", counting_episode)
    monkeypatch.setattr(benchmark, "write_csv", counting_writer)
    for env_id in ("Drubble-v0", "DrubbleJuggle-v0"):
        assert cli.main(["benchmark", "--env", env_id, "--seeds", "1", "--controllers", "zero",
                               "--no-robustness", "--quiet", "--out", str(tmp_path)]) == 0
    assert cli.main(["benchmark", "--env", "DrubbleJuggle-v0", "--no-robustness", "--seeds", "1",
                     "--quiet", "--out", str(tmp_path)]) == 0
    assert episodes[:2] == ["Drubble-v0", "DrubbleJuggle-v0"] and len(episodes) == 2 + 4
    assert writes == ["benchmark.csv", "juggle_benchmark.csv", "juggle_benchmark.csv"]


# ----------------------------------------------------------------- physical actions


@pytest.fixture(scope="module")
def physical_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("phys") / "run"
    assert cli.main(["--env", "Drubble-v0", "--out", str(out), "--timesteps", "512",
                       *QUIET, "--hyperparams", *HYPERPARAMS, "env_kwargs={physical_actions: true}",
                       # a plain MLP: the benchmark test below sets its action head by hand
                       "policy=MlpPolicy", "--video-steps", "0", "--final-eval-seeds", "3"]) == 0
    return out


def test_physical_action_runs_get_a_baseline_built_for_their_scaling(physical_run):
    final = json.loads((physical_run / "final_eval.json").read_text())
    # LQR on the normalized env reaches ~458 on these starts; built for normalized
    # actions and fed to a physical-action env it scored ~64
    nominal = make_env("Drubble-v0")
    from drubble_gym.controllers import LQRController

    reference, _, _ = mean_return(nominal, LQRController.from_env(nominal), range(3))
    nominal.close()
    assert final["baseline"] == "lqr"
    assert final["baseline_mean"] == pytest.approx(reference, rel=1e-3)
    assert final["baseline_figures"]["success"] == 1.0


def test_physical_action_benchmark_scales_every_controller_and_never_clips_the_policy(
        physical_run, tmp_path):
    from stable_baselines3 import PPO

    run = tmp_path / "run"
    shutil.copytree(physical_run, run)
    model = PPO.load(run / "model.zip", device="cpu")
    model.policy.action_net.weight.data[:] = 0.0
    model.policy.action_net.bias.data[:] = 50.0  # 50 N, N, N, N·m: far outside ±1
    model.save(run / "model.zip")
    out = tmp_path / "bench"
    assert cli.main(["benchmark", "--seeds", "2", "--no-robustness", "--quiet", "--policy",
                     str(run),
                           "--out", str(out)]) == 0
    by = {r["controller"]: r for r in _csv(out / "benchmark.csv")}
    assert float(by["lqr"]["success_rate"]) == 1.0 and float(by["pd"]["success_rate"]) == 1.0
    assert float(by["lqr"]["return_mean"]) > 400 and float(by["pd"]["return_mean"]) > 400
    # random actions span the forces, not ±1 N
    assert float(by["random"]["max_abs_Qx_N"]) > 100
    assert float(by["policy"]["max_abs_Qx_N"]) == pytest.approx(50.0, rel=1e-4)
    assert float(by["policy"]["max_abs_Qth_Nm"]) == pytest.approx(50.0, rel=1e-4)


# ----------------------------------------------------------------- refusals


@pytest.fixture(scope="module")
def drubble_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("drubble") / "run"
    assert cli.main(["--env", "Drubble-v0", "--out", str(out), "--timesteps", "512",
                       *QUIET, "--hyperparams", *HYPERPARAMS, "--video-steps", "0",
                       "--final-eval-seeds", "0"]) == 0
    return out


def test_a_policy_of_another_env_is_refused_up_front(drubble_run, tmp_path):
    out = tmp_path / "bench"
    with pytest.raises(SystemExit, match=r"observations of shape \(8,\).*DrubbleJuggle-v0"):
        cli.main(["benchmark", "--env", "DrubbleJuggle-v0", "--seeds", "1", "--quiet",
                        "--policy", str(drubble_run), "--out", str(out)])
    assert not out.exists()  # refused before anything ran


def test_a_normalized_run_without_its_statistics_is_refused(drubble_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(drubble_run, run)
    (run / "vecnormalize.pkl").unlink()
    with pytest.raises(SystemExit, match="normalization.*vecnormalize.pkl are missing"):
        cli.main(["evaluate", str(run), "--seeds", "1"])
    with pytest.raises(SystemExit, match="--policy.*vecnormalize.pkl are missing"):
        cli.main(["benchmark", "--seeds", "1", "--policy", str(run), "--out", str(tmp_path / "b")])


def test_a_failing_baseline_is_not_hidden(tmp_path, monkeypatch):
    from train.profiles import registry as tasks

    def broken(env):
        raise RuntimeError("the baseline cannot be built for this env")

    monkeypatch.setitem(tasks.SEAT.controllers, "lqr", broken)
    with pytest.raises(RuntimeError, match="baseline cannot be built"):
        cli.main(["--env", "Drubble-v0", "--out", str(tmp_path / "run"), "--timesteps", "256",
                    *QUIET, "--hyperparams", *HYPERPARAMS, "--video-steps", "0",
                    "--final-eval-seeds", "0"])
    # the trained model is kept
    assert (tmp_path / "run" / "model.zip").is_file()
