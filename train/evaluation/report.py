"""What a finished training run reports: the baseline on the evaluation seeds, the time
to reach it, the learning curve, the GIF and the final evaluation on the benchmark seeds
(``final_eval.json``), all recorded in ``run.json``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from train.profiles.envs import make_env
from train.profiles.episodes import mean_return
from train.profiles.registry import TaskProfile, profile_for
from train.runs.curves import first_reached, learning_curve
from train.runs.folder import atomic_write, one_line, write_run
from train.runs.layout import LEADERBOARD_DIR, MODEL_FILE
from train.sb3.checkpoints import run_algo
from train.sb3.envs import eval_seeds


def baseline_on_eval_seeds(env_id: str, cfg: dict, seeds: list[int] | None = None
                           ) -> float | None:
    """The task baseline's mean return on the fixed evaluation seeds, or on ``seeds``
    (None without a baseline)."""
    profile = profile_for(env_id)
    if profile.baseline is None:
        return None
    env = make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
    try:
        return mean_return(env, profile.make_baseline(env),
                                  eval_seeds(cfg) if seeds is None else seeds)[0]
    finally:
        env.close()


def time_to_baseline(out: Path, baseline: float | None, results: str = "results",
                     suffix: str = "") -> dict:
    """``time_to_baseline_s`` and ``timesteps_to_baseline`` of a run (see the module
    docstring), from ``eval/evaluations.npz``; None for both when not reached.

    ``results="benchmark_results"`` reads the evaluations on the benchmark seeds
    instead (``baseline`` then being the baseline's mean on those seeds); the keys
    then end in ``suffix``."""
    none = {f"time_to_baseline{suffix}_s": None, f"timesteps_to_baseline{suffix}": None}
    npz = Path(out) / "eval" / "evaluations.npz"
    if baseline is None or not npz.is_file():
        return none
    data = np.load(npz)
    if "wall_s" not in data.files or results not in data.files or not len(data["timesteps"]):
        return none
    i = first_reached(np.mean(data[results], axis=1), baseline, data["wall_s"])
    if i is None:
        return none
    return {f"time_to_baseline{suffix}_s": round(float(data["wall_s"][i]), 1),
            f"timesteps_to_baseline{suffix}": int(data["timesteps"][i])}


#: the trajectory-optimization ceiling of Drubble-v0 (python -m train ceiling)
CEILING_FOLDER = LEADERBOARD_DIR


def ceiling_for(env_id: str, cfg: dict) -> dict | None:
    """The ceiling of ``leaderboard/ceiling.csv`` (``train.leaderboard.load_ceiling``)
    for the nominal ``Drubble-v0``, None for other envs or when the file is absent."""
    if env_id != "Drubble-v0" or cfg.get("env_kwargs"):
        return None
    from train.leaderboard.page import load_ceiling

    try:
        return load_ceiling(CEILING_FOLDER)
    except ValueError as exc:
        print(f"warning: no ceiling line in the learning curve: {one_line(exc)}")
        return None


def finish(out: Path, run: dict, args) -> None:
    """Artefacts after training: the task's baseline on the evaluation seeds,
    learning curve, GIF, final evaluation against the baseline."""
    env_id = run["env_id"]
    cfg = run["hyperparams"]
    profile = profile_for(env_id)
    baseline = baseline_on_eval_seeds(env_id, cfg)
    run["baseline"] = profile.baseline
    run["baseline_eval_seeds_return"] = baseline
    reached, benchmark_baseline = _times_to_baseline(out, env_id, cfg, baseline)
    run.update(reached)
    title = f"{run_algo(run).upper()}{' + LQR residual' if run.get('residual') else ''} {env_id}"
    learning_curve(out, out / "learning_curve.png", baseline=baseline,
                         baseline_label=profile.baseline_label or "", title=title,
                         benchmark_baseline=benchmark_baseline,
                         ceiling=ceiling_for(env_id, cfg))
    if args.video_steps > 0:
        _policy_gif(out, cfg, args.video_steps)
    if args.final_eval_seeds > 0 and (out / MODEL_FILE).is_file():
        _final_eval(out, run, reached, baseline, args.final_eval_seeds)
    _print_times_to_baseline(profile, reached, baseline, benchmark_baseline,
                             int(cfg.get("benchmark_eval_episodes", 0)))
    if run.get("profile"):
        print("wall-clock of training: " + ", ".join(
            f"{k[:-2]} {v:.0f} s" for k, v in run["profile"].items()))
    write_run(out, run)


def _times_to_baseline(out: Path, env_id: str, cfg: dict,
                       baseline: float | None) -> tuple[dict, float | None]:
    """``(reached, benchmark_baseline)``: when the run's evaluations first reached the
    baseline (:func:`time_to_baseline`) and, with ``benchmark_eval_episodes``, the
    baseline on the benchmark seeds and when the benchmark evaluations reached it (None
    without)."""
    reached = time_to_baseline(out, baseline)
    n_benchmark = int(cfg.get("benchmark_eval_episodes", 0))
    benchmark_baseline = None
    if n_benchmark > 0 and baseline is not None:
        benchmark_baseline = baseline_on_eval_seeds(env_id, cfg, list(range(n_benchmark)))
        reached.update(time_to_baseline(out, benchmark_baseline, "benchmark_results",
                                        "_on_benchmark_seeds"))
        reached["baseline_benchmark_seeds_return"] = benchmark_baseline
    return reached, benchmark_baseline


def _policy_gif(out: Path, cfg: dict, steps: int) -> None:
    """``policy.gif``: ``steps`` steps of the run's policy from the first evaluation seed
    (a warning instead when the renderer's dependencies are missing)."""
    import gymnasium as gym

    try:
        from train.evaluation import video

        video.record_gif(out, out / "policy.gif", steps=steps, seed=eval_seeds(cfg)[0])
    except (ImportError, gym.error.DependencyNotInstalled) as exc:
        print(f"warning: could not write policy.gif: {one_line(exc)}")


def _final_eval(out: Path, run: dict, reached: dict, baseline: float | None,
                n_seeds: int) -> None:
    """The final model against the baseline on the seeds ``0..n_seeds-1``: into
    ``run["final_eval"]`` and ``final_eval.json``, and printed."""
    from train.evaluation.evaluate import evaluate_run, summary_lines

    result = evaluate_run(out, seeds=range(n_seeds), compare_baseline=True)
    result.update(reached, baseline_eval_seeds_return=baseline,
                  elapsed_s=run.get("elapsed_s"), timesteps=run.get("timesteps_done"),
                  profile=run.get("profile"))
    run["final_eval"] = result
    text = json.dumps(result, indent=2)
    atomic_write(out / "final_eval.json", lambda tmp: tmp.write_text(text))
    for line in summary_lines(result):
        print(f"final model, {line}")


def _print_times_to_baseline(profile: TaskProfile, reached: dict, baseline: float | None,
                             benchmark_baseline: float | None, n_benchmark: int) -> None:
    """When the run reached the baseline on the evaluation seeds and on the benchmark
    seeds (each when it has that baseline), or that it did not."""
    if baseline is not None:
        when = ("not reached" if reached["time_to_baseline_s"] is None else
                f"{reached['time_to_baseline_s']:.0f} s ({reached['timesteps_to_baseline']} "
                "timesteps)")
        print(f"time to {profile.baseline} on the evaluation seeds ({baseline:.1f}): {when}")
    if benchmark_baseline is not None:
        t = reached["time_to_baseline_on_benchmark_seeds_s"]
        when = ("not reached" if t is None else
                f"{t:.0f} s ({reached['timesteps_to_baseline_on_benchmark_seeds']} timesteps)")
        print(f"time to {profile.baseline} on the benchmark seeds 0..{n_benchmark - 1} "
              f"({benchmark_baseline:.1f}): {when}")
