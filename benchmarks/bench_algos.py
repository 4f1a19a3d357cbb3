"""Training throughput of two algorithms' entries, side by side in one process.

Each algorithm's entry (default: ``Drubble-v0/robust`` of ``train/hyperparams/ppo.yml``
and of ``train/hyperparams/ppo_lstm.yml``) is built as ``python -m train`` builds it (the
native vector env under ``VecNormalize``, the entry's policy and arguments, one torch
thread, one numba thread), warmed up for one rollout, then ``model.learn`` runs for
``--steps`` more steps, the algorithms taking turns for ``--rounds`` rounds. It prints
the seconds and env steps per second (rollouts and updates, no evaluations) of each
round, so that both see the same load on a shared machine.

    python benchmarks/bench_algos.py                          # ppo against ppo_lstm
    python benchmarks/bench_algos.py --algos ppo a2c --entry "" --steps 131072
"""

from __future__ import annotations

import argparse
import time

from stable_baselines3.common.vec_env import VecNormalize

from train.sb3.checkpoints import algo_class
from train.sb3.config import ALGOS, default_config, entry_key, load_hyperparams, normalize_kwargs
from train.sb3.envs import build_train_env, make_history_env
from train.sb3.fit import model_kwargs, policy_for, set_threads


def build(algo: str, env_id: str, entry: str | None, seed: int):
    """The model of ``algo``'s entry for ``env_id`` on its training env."""
    cfg, found = load_hyperparams(entry_key(env_id, entry), default_config(algo))
    if not found:
        raise SystemExit(f"error: {default_config(algo)} has no entry "
                         f"{entry_key(env_id, entry)!r}")
    n_envs = int(cfg["n_envs"])
    venv = build_train_env(env_id, cfg, n_envs, seed, None, False, None)
    norm = normalize_kwargs(cfg)
    if norm is not None:
        venv = VecNormalize(venv, **norm)
    kwargs = model_kwargs(cfg, algo, int(venv.action_space.shape[0]))
    probe = make_history_env(env_id, 0, **dict(cfg.get("env_kwargs") or {}))
    try:
        policy = policy_for(cfg, algo, probe, kwargs)
    finally:
        probe.close()
    model = algo_class(algo)(policy, venv, seed=seed, device="cpu", verbose=0, **kwargs)
    model.learn(int(cfg.get("n_steps", 64)) * n_envs)  # one rollout: kernels compiled
    return model


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", choices=ALGOS, default=["ppo", "ppo_lstm"])
    p.add_argument("--env", default="Drubble-v0")
    p.add_argument("--entry", default="robust", help="the entry's name ('' for the default)")
    p.add_argument("--steps", type=int, default=65_536, help="steps per round and algorithm")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--seed", type=int, default=10_000)
    args = p.parse_args(argv)
    set_threads(1, 1)
    models = {a: build(a, args.env, args.entry or None, args.seed) for a in args.algos}
    seconds: dict[str, list[float]] = {a: [] for a in models}
    for _ in range(args.rounds):
        for algo, model in models.items():
            t0 = time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            seconds[algo].append(time.perf_counter() - t0)
    for algo, ts in seconds.items():
        rates = ", ".join(f"{args.steps / t:,.0f}" for t in ts)
        print(f"{algo}: {', '.join(f'{t:.1f}' for t in ts)} s for {args.steps:,} steps "
              f"each: {rates} steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
