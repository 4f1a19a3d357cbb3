"""``python -m train.evaluate OUT``: a trained run's return on the benchmark seeds.

Loads ``OUT/model.zip`` (``--best``: ``best_model.zip``) with its VecNormalize
statistics, runs it deterministically from the starts ``reset(seed=s)`` for
``s = 0 .. --seeds - 1`` and prints mean ± std of the return (and, on a Drubble
env, the LQR controller's on the same starts). ``--render`` shows it in a window.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import common


def load_policy(run_dir, which="final", deterministic=True):
    from drubble_gym.controllers import PolicyController

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"run folder not found: {run_dir}")
    run = common.read_run(run_dir)
    return run, PolicyController.from_run(run_dir, which=which, deterministic=deterministic)


def evaluate_run(run_dir, seeds=range(common.BENCHMARK_SEEDS), which="final",
                 deterministic=True, render=False, compare_lqr=False) -> dict:
    import torch

    torch.set_num_threads(1)
    run, ctrl = load_policy(run_dir, which, deterministic)
    env_id = run["env_id"]
    kwargs = dict(run["hyperparams"].get("env_kwargs") or {})
    env = common.make_env(env_id, render_mode="human" if render else None, **kwargs)
    seeds = [int(s) for s in seeds]
    returns = [common.run_episode(env, ctrl, seed=s, render=render)["return"] for s in seeds]
    result = {
        "run": str(run_dir),
        "env_id": env_id,
        "model": which,
        "seeds": [seeds[0], seeds[-1]] if seeds else [],
        "n": len(seeds),
        "mean": float(np.mean(returns)),
        "std": float(np.std(returns)),
        "returns": returns,
    }
    if compare_lqr and common.is_drubble(env_id):
        lqr_env = common.make_env(env_id, **kwargs) if render else env
        m, s, _ = common.mean_return(lqr_env, common.lqr_for_env(lqr_env), seeds)
        result.update(lqr_mean=m, lqr_std=s)
        if lqr_env is not env:
            lqr_env.close()
    env.close()
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.evaluate", description=__doc__.split("\n")[0])
    p.add_argument("run", help="training run folder (the --out of python -m train)")
    p.add_argument("--seeds", type=int, default=common.BENCHMARK_SEEDS,
                   help="seeds 0..N-1 (default 100)")
    p.add_argument("--best", action="store_true",
                   help="evaluate best_model.zip instead of model.zip")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    p.add_argument("--render", action="store_true", help="show the episodes in a window")
    p.add_argument("--no-lqr", action="store_true", help="do not run the LQR comparison")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    args = p.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("error: --seeds must be at least 1")
    try:
        result = evaluate_run(
            args.run, seeds=range(args.seeds), which="best" if args.best else "final",
            deterministic=not args.stochastic, render=args.render, compare_lqr=not args.no_lqr,
        )
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['env_id']}  {args.run} ({result['model']} model, "
          f"{'stochastic' if args.stochastic else 'deterministic'})")
    print(f"return on seeds 0..{args.seeds - 1}: {result['mean']:.1f} ± {result['std']:.1f}")
    if "lqr_mean" in result:
        print(f"LQR on the same seeds:   {result['lqr_mean']:.1f} ± {result['lqr_std']:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
