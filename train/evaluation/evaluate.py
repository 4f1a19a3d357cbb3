"""``python -m train evaluate OUT``: a trained run's return on the benchmark seeds.

Loads ``OUT/model.zip`` (``--best``: ``best_model.zip``) with its VecNormalize
statistics (a run trained with normalization whose statistics are missing is
refused), runs it deterministically from the starts ``reset(seed=s)`` for
``s = 0 .. --seeds - 1`` and prints mean ± std of the return, the task's own
figures (``train/profiles/registry.py``: seat success and error on ``Drubble-v0``, bounces
and score on ``DrubbleJuggle-v0``) and the same for the task's baseline
controller on the same starts (LQR on ``Drubble-v0``, the game's computer
player on ``DrubbleJuggle-v0``; none for other env ids). ``--render`` shows it
in a window.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from train.policies.load import check_policy_fits, load_run_policy
from train.profiles import episodes
from train.profiles.envs import BENCHMARK_SEEDS, make_env
from train.profiles.registry import profile_for
from train.runs.folder import read_run


def _figures(env, controller, seeds, profile, render=False) -> tuple[list[float], dict]:
    returns, figures = [], []
    for s in seeds:
        ep = episodes.run_episode(env, controller, seed=s, render=render)
        returns.append(ep["return"])
        figures.append(profile.episode_figures(ep, env))
    means = {k: float(np.mean([f[k] for f in figures])) for k in profile.eval_figures}
    return returns, means


def evaluate_run(run_dir, seeds: Iterable[int] = range(BENCHMARK_SEEDS),
                 which: str = "final", deterministic: bool = True, render: bool = False,
                 compare_baseline: bool = False) -> dict:
    """The run's policy (and, with ``compare_baseline``, the task's baseline) on ``seeds``.

    Returns a dict with ``mean``, ``std``, ``returns``, ``figures`` (the task's
    per-episode figures, averaged), and ``baseline`` (its name or None),
    ``baseline_mean``, ``baseline_std``, ``baseline_figures``.
    """
    import torch

    torch.set_num_threads(1)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("give at least one seed")
    ctrl = load_run_policy(run_dir, which, deterministic)
    run = read_run(Path(run_dir))
    env_id = run["env_id"]
    profile = profile_for(env_id)
    kwargs = dict(run["hyperparams"].get("env_kwargs") or {})
    env = make_env(env_id, render_mode="human" if render else None, **kwargs)
    try:
        check_policy_fits(ctrl, env)
        returns, figures = _figures(env, ctrl, seeds, profile, render)
    finally:
        env.close()
    result = {
        "run": str(run_dir),
        "env_id": env_id,
        "model": which,
        "seeds": [seeds[0], seeds[-1]],
        "n": len(seeds),
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "returns": returns,
        "figures": figures,
        "baseline": None,
    }
    if compare_baseline and profile.baseline is not None:
        env = make_env(env_id, **kwargs)
        try:
            b_returns, b_figures = _figures(env, profile.make_baseline(env), seeds, profile)
        finally:
            env.close()
        result.update(baseline=profile.baseline, baseline_label=profile.baseline_label,
                      baseline_mean=float(np.mean(b_returns)),
                      baseline_std=float(np.std(b_returns)), baseline_figures=b_figures)
    return result


def summary_lines(result: dict) -> list[str]:
    """Human-readable lines of an ``evaluate_run`` result."""
    seeds = f"seeds {result['seeds'][0]}..{result['seeds'][1]}"

    def figures(fig: dict) -> str:
        text = [f"{k} {v:.3g}" if abs(v) < 1000 else f"{k} {v:.0f}" for k, v in fig.items()]
        return "   " + ", ".join(text) if text else ""

    lines = [f"return on {seeds}: {result['mean']:.1f} ± {result['std']:.1f}"
             + figures(result["figures"])]
    if result.get("baseline") is not None:
        lines.append(f"{result['baseline_label']} ({result['baseline']}) on the same seeds: "
                     f"{result['baseline_mean']:.1f} ± {result['baseline_std']:.1f}"
                     + figures(result["baseline_figures"]))
    return lines


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train evaluate", description=__doc__.split("\n")[0])
    p.add_argument("run", help="training run folder (the --out of python -m train)")
    p.add_argument("--seeds", type=int, default=BENCHMARK_SEEDS,
                   help="seeds 0..N-1 (default 100)")
    p.add_argument("--best", action="store_true",
                   help="evaluate best_model.zip instead of model.zip")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    p.add_argument("--render", action="store_true", help="show the episodes in a window")
    p.add_argument("--no-baseline", "--no-lqr", dest="no_baseline", action="store_true",
                   help="do not run the task's baseline controller")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise SystemExit("error: --seeds must be at least 1")
    try:
        result = evaluate_run(
            args.run, seeds=range(args.seeds), which="best" if args.best else "final",
            deterministic=not args.stochastic, render=args.render,
            compare_baseline=not args.no_baseline,
        )
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['env_id']}  {args.run} ({result['model']} model, "
          f"{'stochastic' if args.stochastic else 'deterministic'})")
    for line in summary_lines(result):
        print(line)
    return 0
