"""``python -m train tune``: sweep PPO's configuration with Ray Tune and ASHA early stopping.

Two backends:

* ``--backend rllib`` (default): Tune's native RLlib trainable (the ``PPO``
  algorithm class) with search spaces in the ``PPOConfig``. The metric is the
  deterministic policy's mean return from seeds 1000..1019 after each training
  iteration (``eval_return``, :class:`train.rllib.callbacks.SeedReturn`); ASHA
  stops weak trials at the rungs.
* ``--backend sb3``: a function trainable per trial that runs ``python -m train``
  (Stable-Baselines3) in a subprocess with ``--hyperparams``, in ``--rungs``
  segments (the first with ``--out``, the others with ``--resume``); after each
  segment it reports the final-model return on benchmark seeds ``0 ..
  --eval-seeds - 1`` read from the run's ``final_eval.json``, and ASHA stops
  weak trials between segments.

Writes to ``--out`` (default ``runs/tune-<backend>-<env id>``): ``best.yml``, the
best trial's configuration in the Zoo format (a mapping keyed by env id, usable
as ``--config best.yml`` of ``python -m train`` for sb3 or of
``python -m train --backend rllib`` for rllib), ``trials.csv`` (every trial's
sampled values, last metric and iterations) and Tune's own trial folders under
``tune/``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from train.profiles.registry import check_env_id
from train.rllib import backend as rb
from train.runs.folder import atomic_write
from train.runs.layout import REPO_ROOT

#: what an RLlib trial reports after each iteration (train.rllib.callbacks.SeedReturn's
#: METRIC: the return from seeds 1000..1019, which the benchmark never plays)
RLLIB_METRIC = "eval_return"
SB3_METRIC = "eval_return"


def rllib_search_space() -> dict[str, Any]:
    """RLlib PPO keys (names as in ``train.rllib.backend``) and their Tune distributions:
    the three settings the SB3 sweeps of ``Drubble-v0`` found most sensitive (the learning
    rate, constant within a trial; the epochs; the minibatch size)."""
    from ray import tune

    return {
        "lr": tune.loguniform(3e-4, 3e-3),
        "num_epochs": tune.choice([5, 10, 15]),
        "minibatch_size": tune.choice([1024, 2048, 4096]),
    }


def sb3_search_space() -> dict[str, Any]:
    """SB3 PPO keys (names as in ``train/hyperparams/ppo.yml``) and their Tune distributions."""
    from ray import tune

    return {
        "learning_rate": tune.loguniform(1e-4, 1e-3),
        "gamma": tune.choice([0.98, 0.99, 0.995]),
        "gae_lambda": tune.choice([0.9, 0.95, 0.98]),
        "n_epochs": tune.choice([5, 10, 20]),
        "ent_coef": tune.choice([0.0, 0.001]),
    }


def overrides_to_cli(values: dict[str, Any]) -> list[str]:
    """``{"gamma": 0.99}`` -> ``["gamma=0.99"]`` (JSON is YAML, which ``--hyperparams`` parses)."""
    return [f"{key}={json.dumps(value)}" for key, value in values.items()]


# --------------------------------------------------------------------------- SB3


def sb3_trial(config: dict, *, env_id: str, base: dict, timesteps: int, rungs: int,
              eval_seeds: int) -> None:
    """One Tune trial of the SB3 backend: ``python -m train`` in ``rungs`` segments."""
    from ray import tune

    out = Path(tune.get_context().get_trial_dir()).resolve() / "run"
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{REPO_ROOT}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep)
    common = ["--final-eval-seeds", str(eval_seeds), "--video-steps", "0", "--no-progress",
              "--no-tensorboard"]
    for rung in range(1, rungs + 1):
        steps = max(1, timesteps * rung // rungs)
        if rung == 1:
            cmd = [sys.executable, "-m", "train", "--env", env_id, "--out", str(out),
                   "--timesteps", str(steps), *common,
                   "--hyperparams", *overrides_to_cli({**base, **config})]
        else:
            cmd = [sys.executable, "-m", "train", "--resume", str(out),
                   "--timesteps", str(steps), *common]
        proc = subprocess.run(cmd, cwd=REPO_ROOT, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(
                f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
        result = json.loads((out / "final_eval.json").read_text())
        tune.report({SB3_METRIC: float(result["mean"]), "timesteps": steps})


def sb3_best_entry(env_id: str, best: dict, config_path: str | None,
                   base: dict) -> dict[str, Any]:
    """The SB3 Zoo entry: the file's entry for ``env_id``, ``base`` and the best values."""
    import yaml

    from train.sb3.config import DEFAULT_CONFIG

    path = Path(config_path) if config_path else DEFAULT_CONFIG
    table = yaml.safe_load(path.read_text()) or {}
    entry = dict(table.get(env_id) or {})
    entry.update(base)
    entry.update(best)
    return entry


# --------------------------------------------------------------------------- RLlib


def rllib_param_space(env_id: str, cfg: dict, space: dict, seed: int):
    """The ``PPOConfig`` with Tune distributions in place of the swept keys, each trial
    scored by :class:`train.rllib.callbacks.SeedReturn`."""
    from train.rllib.callbacks import SeedReturn

    config = rb.build_config(env_id, cfg, seed).callbacks(SeedReturn)
    training = {k: v for k, v in space.items() if k in rb.TRAINING_KEYS}
    return config.training(**training)


# --------------------------------------------------------------------------- driver


def _scalar(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else value


def _lookup(mapping: dict | None, key: str) -> Any:
    """``mapping["a"]["b"]`` for ``key="a/b"`` (Tune's flattened metric names), or None."""
    value: Any = mapping or {}
    if key in value:
        return value[key]
    for part in key.split("/"):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _sampled(config: dict, key: str) -> Any:
    """A swept value from a trial's config (RLlib stores ``lambda_`` as ``lambda``)."""
    return _scalar(config[key] if key in config else config[key.rstrip("_")])


def run_sweep(args: argparse.Namespace) -> dict:
    """Run the sweep; return ``{"best": {...}, "metric": .., "best_metric": .., "out": ..}``."""
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler

    from train.sb3.config import parse_overrides

    env_id = check_env_id(args.env)
    overrides = parse_overrides(args.hyperparams)
    out = Path(args.out or Path("runs") / f"tune-{args.backend}-{env_id}").resolve()
    out.mkdir(parents=True, exist_ok=True)
    storage = out / "tune"
    cfg, space, metric, max_t, trainable, param_space, stop = _trials(args, env_id, overrides)
    if args.grace_period > max_t:
        raise ValueError(f"--grace-period ({args.grace_period}) exceeds the trials' "
                         f"{max_t} iterations")
    scheduler = ASHAScheduler(time_attr="training_iteration", max_t=max_t,
                              grace_period=args.grace_period, reduction_factor=2)
    tuner = tune.Tuner(
        trainable,
        param_space=param_space,
        tune_config=tune.TuneConfig(metric=metric, mode="max", scheduler=scheduler,
                                    num_samples=args.num_samples),
        run_config=tune.RunConfig(name=f"{args.backend}-{env_id}", storage_path=str(storage),
                                  stop=stop, verbose=0),
    )
    rows, best_row = _trial_rows(tuner.fit(), space, metric)
    if best_row is None:
        raise SystemExit(f"error: no trial reported a finite {metric}; see {storage}")
    best = {k: best_row[k] for k in space}
    entry = ({**cfg, **best} if args.backend == "rllib"
             else sb3_best_entry(env_id, best, args.config, cfg))
    _write_results(out, rows, args, env_id, entry, metric, best_row[metric])
    return {"best": best, "metric": metric, "best_metric": best_row[metric], "out": str(out),
            "trials": rows}


def _trials(args: argparse.Namespace, env_id: str, overrides: dict) -> tuple:
    """``(cfg, space, metric, max_t, trainable, param_space, stop)`` of the backend's sweep;
    starts Ray (its numba kernels warmed in the driver first)."""
    from ray import tune

    if args.backend == "rllib":
        cfg = rb.hyperparams_for(env_id, args.config, overrides)
        max_t = max(1, math.ceil(args.timesteps / cfg["train_batch_size"]))
        rb.warm_numba_cache(env_id, cfg["env_kwargs"])
        rb.init_ray(args.address, args.num_cpus)
        space = rllib_search_space()
        return (cfg, space, RLLIB_METRIC, max_t, "PPO",
                rllib_param_space(env_id, cfg, space, args.seed), {"training_iteration": max_t})
    cfg = dict(overrides)
    rb.warm_numba_cache(env_id, {})
    rb.init_ray(args.address, args.num_cpus)
    trainable = tune.with_resources(
        tune.with_parameters(sb3_trial, env_id=env_id, base=cfg, timesteps=args.timesteps,
                             rungs=args.rungs, eval_seeds=args.eval_seeds),
        {"cpu": 1},
    )
    space = sb3_search_space()
    return cfg, space, SB3_METRIC, args.rungs, trainable, space, None


def _trial_rows(grid: Any, space: dict, metric: str) -> tuple[list[dict], dict | None]:
    """One row per trial (its sampled settings, the metric, its iterations; or its error)
    and the row of the best finite metric (None when no trial has one)."""
    rows, best_row = [], None
    for result in grid:
        if result.error is not None:
            rows.append({"trial": result.path, "error": str(result.error)[:200]})
            continue
        sampled = {k: _sampled(result.config, k) for k in space}
        value = _lookup(result.metrics, metric)
        row = {**sampled, metric: value,
               "iterations": (result.metrics or {}).get("training_iteration"),
               "trial": Path(result.path).name}
        rows.append(row)
        if value is not None and math.isfinite(value) and (
                best_row is None or value > best_row[metric]):
            best_row = row
    return rows, best_row


def _write_results(out: Path, rows: list[dict], args: argparse.Namespace, env_id: str,
                   entry: dict, metric: str, best_metric: float) -> None:
    """``trials.csv`` and ``best.yml`` (the best trial's entry), each written atomically."""
    import yaml

    keys = sorted({k for row in rows for k in row})

    def write_trials(tmp: Path) -> None:
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=keys)
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(out / "trials.csv", write_trials)
    header = (f"# python -m train tune --backend {args.backend}: best of {args.num_samples} "
              f"trials, {metric} = {best_metric:.2f} ({args.timesteps} timesteps)\n")
    text = header + yaml.safe_dump({env_id: entry}, sort_keys=True)
    atomic_write(out / "best.yml", lambda tmp: tmp.write_text(text))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m train tune",
                                description="Sweep PPO hyperparameters with Ray Tune + ASHA.")
    p.add_argument("--backend", choices=["rllib", "sb3"], default="rllib")
    p.add_argument("--env", default="Drubble-v0", help="env id (default: Drubble-v0)")
    p.add_argument("--num-samples", type=int, default=8, help="trials (default 8)")
    p.add_argument("--timesteps", type=int, default=200_000,
                   help="env steps of a trial that ASHA never stops (default 200000)")
    p.add_argument("--rungs", type=int, default=4,
                   help="sb3: training segments per trial, one report each (default 4)")
    p.add_argument("--eval-seeds", type=int, default=10,
                   help="sb3: benchmark seeds 0..N-1 evaluated after each segment (default 10)")
    p.add_argument("--grace-period", type=int, default=1,
                   help="iterations (rllib) or segments (sb3) before ASHA may stop a trial "
                        "(default 1)")
    p.add_argument("--hyperparams", nargs="+", metavar="KEY=VALUE", default=None,
                   help="fixed overrides for every trial, values parsed as YAML")
    p.add_argument("--config", default=None, help="hyperparameter file to start from")
    p.add_argument("--seed", type=int, default=0, help="rllib: the trials' seed (default 0)")
    p.add_argument("--out", default=None, help="output folder (default runs/tune-<backend>-<env>)")
    p.add_argument("--address", default=None, help="Ray cluster to join (default: local Ray)")
    p.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray (default 2)")
    return p


def run(args: argparse.Namespace) -> int:
    for flag in ("num_samples", "timesteps", "rungs", "eval_seeds", "grace_period"):
        if getattr(args, flag) < 1:
            raise SystemExit(f"error: --{flag.replace('_', '-')} must be >= 1")
    try:
        summary = run_sweep(args)
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    finally:
        import ray

        if ray.is_initialized():
            ray.shutdown()
    print(f"best {summary['metric']} = {summary['best_metric']:.2f} with {summary['best']}")
    print(f"best configuration: {summary['out']}/best.yml")
    return 0
