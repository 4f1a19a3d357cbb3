"""One time-limited SB3 training run on the native vector env, scored against LQR.

Reads a Zoo-style entry (``--config FILE`` keyed by ``--env``, the keys of
``train/hyperparams/ppo.yml``), applies ``--hyperparams key=value`` overrides,
trains ``--algo`` (ppo | a2c | sac | td3) on ``make_native_vec_env`` until
``n_timesteps`` or ``--time-limit`` seconds of training, and every
``--eval-every`` seconds of training scores the deterministic policy (with the
run's VecNormalize statistics) on the benchmark starts ``reset(seed=s)``,
``s = 0..99``. Evaluation time is not counted as training time. Prints one JSON
line and appends it to ``--log``; saves ``model.zip`` and ``vecnormalize.pkl``
in ``--out``. ``--residual lqr`` trains the residual policy of
``train.sb3.residual`` instead of a plain one.

    python benchmarks/sweep_sb3.py --algo ppo --config train/hyperparams/ppo.yml \\
        --hyperparams n_envs=64 n_steps=64 batch_size=1024 n_epochs=5 --time-limit 300
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train.sb3.config import (  # noqa: E402
    ALGOS,
    action_noise,
    algo_kwargs,
    load_hyperparams,
    normalize_kwargs,
    parse_overrides,
)


def benchmark_return(model, vecnorm, env_id: str, env_kwargs: dict, seeds, residual: bool
                     ) -> float:
    """Mean return of the deterministic policy from ``reset(seed=s)`` for every seed: the
    benchmark runner's batched episodes (``run_vector_episodes``) on the native vector env,
    the policy seeing the observations normalized with ``vecnorm``'s statistics."""
    import gymnasium as gym

    from drubble_gym.benchmark.runner import run_vector_episodes
    from train.sb3.residual import ResidualLQRVectorWrapper

    seeds = [int(s) for s in seeds]
    venv = gym.make_vec(env_id, num_envs=len(seeds), **env_kwargs)
    if residual:
        venv = ResidualLQRVectorWrapper(venv)

    def act_batch(obs: np.ndarray) -> np.ndarray:
        x = vecnorm.normalize_obs(obs) if vecnorm is not None else obs
        return model.predict(x, deterministic=True)[0]

    try:
        episodes = run_vector_episodes(venv, act_batch, seeds, name="policy", where="sweep")
    finally:
        venv.close()
    return float(episodes["returns"].mean())


def lqr_return(env_id: str, env_kwargs: dict, seeds) -> float:
    import gymnasium as gym

    from drubble_gym.controllers import LQRController
    from train.profiles.episodes import mean_return

    env = gym.make(env_id, **env_kwargs)
    mean, _, _ = mean_return(env, LQRController.from_env(env), seeds)
    env.close()
    return mean


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--env", default="Drubble-v0")
    p.add_argument("--config", required=True, help="Zoo-style YAML keyed by env id")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit", type=float, default=300.0, help="seconds of training")
    p.add_argument("--eval-every", type=float, default=60.0, help="seconds of training")
    p.add_argument("--seeds", type=int, default=100, help="benchmark starts 0..N-1")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--numba-threads", type=int, default=1,
                   help="threads of the vector env's parallel kernel (1: fastest on a loaded box)")
    p.add_argument("--residual", choices=["lqr"], default=None)
    p.add_argument("--zero-init", action="store_true",
                   help="zero the policy's action head (with --residual: start exactly at LQR)")
    p.add_argument("--name", default=None, help="label in the log (default: the overrides)")
    p.add_argument("--out", default=None, help="folder for model.zip + vecnormalize.pkl")
    p.add_argument("--log", default="runs/sweeps.jsonl")
    return p.parse_args(argv)


def sweep_config(args: argparse.Namespace) -> dict:
    """The entry of ``args.env`` in ``args.config`` with the ``--hyperparams`` overrides;
    refuses what only ``python -m train`` can train."""
    cfg, found = load_hyperparams(args.env, args.config)
    if not found:
        raise SystemExit(f"error: no entry for {args.env} in {args.config}")
    cfg.update(parse_overrides(args.hyperparams))
    if cfg.get("log_std_cap") is not None or cfg.get("policy") == "MirrorSymmetricPolicy":
        raise SystemExit("error: log_std_cap and MirrorSymmetricPolicy are python -m train's "
                         "(its callbacks); this script trains plain SB3 configurations")
    return cfg


def build_model(args: argparse.Namespace, cfg: dict, out: Path):
    """The SB3 model of ``args.algo`` on the native vector env of ``cfg`` (residual and
    normalized as asked), its monitor files in ``out/monitor``."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    from train.sb3.residual import ResidualLQRVecEnvWrapper, zero_action_head
    from train.sb3.vec_env import make_native_vec_env

    venv = make_native_vec_env(args.env, n_envs=int(cfg["n_envs"]), seed=args.seed,
                               env_kwargs=dict(cfg.get("env_kwargs") or {}),
                               monitor_dir=out / "monitor")
    if args.residual:
        venv = ResidualLQRVecEnvWrapper(venv)
    norm = normalize_kwargs(cfg)
    if norm is not None:
        venv = VecNormalize(venv, **norm)
    kwargs = algo_kwargs(cfg)
    noise = action_noise(cfg, venv.action_space.shape[0])
    if noise is not None:
        kwargs["action_noise"] = noise
    model = getattr(sb3, args.algo.upper())(cfg.get("policy", "MlpPolicy"), venv,
                                            seed=args.seed, device="cpu", verbose=0, **kwargs)
    if args.zero_init:
        zero_action_head(model)
    return model


class TrainingClock(BaseCallback):
    """Stops the training at ``time_limit`` seconds of it; every ``eval_every`` seconds of
    training scores the policy with ``score(model)`` (not counted as training) and appends
    ``{train_s, cpu_s, steps, return}`` to ``curve``, printing it."""

    def __init__(self, time_limit: float, eval_every: float, score) -> None:
        super().__init__()
        self.time_limit, self.eval_every, self.score = time_limit, eval_every, score
        self.train_s = self.eval_s = 0.0
        self.next_eval = eval_every
        self.curve: list[dict] = []
        self.cpu0 = time.process_time()

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()

    def _on_step(self) -> bool:
        now = self.train_s + time.perf_counter() - self.t0
        if now >= self.next_eval:
            self.train_s = now
            started = time.perf_counter()
            ret = self.score(self.model)
            self.eval_s += time.perf_counter() - started
            self.curve.append({"train_s": round(self.train_s, 1),
                               "cpu_s": round(time.process_time() - self.cpu0, 1),
                               "steps": int(self.model.num_timesteps), "return": round(ret, 2)})
            print(json.dumps(self.curve[-1]), flush=True)
            self.next_eval += self.eval_every
            self.t0 = time.perf_counter()
        return now < self.time_limit

    def training_seconds(self) -> float:
        return self.train_s + time.perf_counter() - self.t0


def write_result(result: dict, log: str) -> None:
    print(json.dumps(result), flush=True)
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as f:
        f.write(json.dumps(result) + "\n")


def main(argv=None) -> int:
    args = parse_args(argv)
    import numba
    import torch

    torch.set_num_threads(max(1, args.threads))
    numba.set_num_threads(max(1, min(args.numba_threads, numba.config.NUMBA_NUM_THREADS)))
    cfg = sweep_config(args)
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    out = Path(args.out or f"runs/sweep/{args.algo}_{int(time.time())}")
    out.mkdir(parents=True, exist_ok=True)
    model = build_model(args, cfg, out)
    seeds = range(args.seeds)

    def score(m) -> float:
        return benchmark_return(m, m.get_vec_normalize_env(), args.env, env_kwargs, seeds,
                                bool(args.residual))

    clock = TrainingClock(args.time_limit, args.eval_every, score)
    wall0 = time.perf_counter()
    model.learn(total_timesteps=int(cfg["n_timesteps"]), callback=clock)
    train_s, cpu_s = clock.training_seconds(), time.process_time() - clock.cpu0
    final, lqr = score(model), lqr_return(args.env, env_kwargs, seeds)
    model.save(str(out / "model.zip"))
    if model.get_vec_normalize_env() is not None:
        model.get_vec_normalize_env().save(str(out / "vecnormalize.pkl"))
    write_result({
        "name": args.name or " ".join(args.hyperparams) or "defaults",
        "algo": args.algo, "env": args.env, "residual": args.residual, "zero_init": args.zero_init,
        "config": args.config, "overrides": args.hyperparams, "seed": args.seed,
        "threads": args.threads, "numba_threads": numba.get_num_threads(),
        "n_envs": int(cfg["n_envs"]), "steps": int(model.num_timesteps),
        "train_s": round(train_s, 1), "eval_s": round(clock.eval_s, 1),
        "cpu_s_train_and_eval": round(cpu_s, 1), "wall_s": round(time.perf_counter() - wall0, 1),
        "final_return": round(final, 2), "lqr_return": round(lqr, 2),
        "first_above_lqr": next((c for c in clock.curve if c["return"] >= lqr), None),
        "curve": clock.curve, "loadavg_1min": round(os.getloadavg()[0], 2), "out": str(out),
    }, args.log)
    model.get_env().close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
