"""SB3 rollout collection: the native vector env through the adapter vs DummyVecEnv.

A PPO policy (the ``Drubble-v0`` entry of ``train/hyperparams/ppo.yml``: pi
[128, 128], vf [256, 256], untrained) acts with ``policy.predict`` (stochastic,
as during rollouts) on ``VecNormalize`` over each vector env, no training: the
env-steps per second SB3 can collect. Both vector envs are measured side by
side in one process, alternating, best of ``--rounds``; the ratio is
adapter / DummyVecEnv at the same number of envs.

    python benchmarks/bench_sb3.py                 # 8 and 64 envs
    python benchmarks/bench_sb3.py --envs 8 64 256 --numba-threads 0

``--numba-threads 0`` keeps numba's default thread count for the vector env's
parallel kernel; the default, 1, runs it on one thread, which is faster when
other processes keep the cores busy.

``--gradient`` measures PPO's update instead: one rollout of the ``Drubble-v0``
entry's sampler (``n_envs`` x ``n_steps`` on the native vector env) is
collected once, then ``model.train()`` (``n_epochs`` passes of minibatches of
``batch_size``) is timed with one torch thread and with two, alternating,
best of ``--rounds``; it prints the seconds per update and per 1,000 samples.

    python benchmarks/bench_sb3.py --gradient

``--symmetric`` times the same update for ``MlpPolicy`` and for
``train.sb3.symmetry.MirrorSymmetricPolicy`` (the entry's networks, one torch
thread), each on its own rollout, alternating, best of ``--rounds``, and prints
the ratio.

    python benchmarks/bench_sb3.py --symmetric
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def rollout_rate(model, venv, steps: int) -> float:
    """Env-steps per second of ``steps`` policy-acting vector steps on ``venv``."""
    obs = venv.reset()
    for _ in range(10):  # warm-up
        action, _ = model.predict(obs, deterministic=False)
        obs, _, _, _ = venv.step(action)
    t0 = time.perf_counter()
    for _ in range(steps):
        action, _ = model.predict(obs, deterministic=False)
        obs, _, _, _ = venv.step(action)
    return steps * venv.num_envs / (time.perf_counter() - t0)


def _entry_model(cfg: dict):
    """PPO with the ``Drubble-v0`` entry ``cfg`` (its policy as ``python -m train`` builds
    it) on ``VecNormalize`` over the native vector env, its rollout buffer filled once
    (``learn`` of one rollout, which also trains once)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from train.profiles.envs import make_env
    from train.sb3.config import algo_kwargs
    from train.sb3.fit import policy_for
    from train.sb3.vec_env import make_native_vec_env

    kwargs = algo_kwargs(cfg)
    probe = make_env("Drubble-v0")
    policy = policy_for(cfg, "ppo", probe, kwargs)
    probe.close()
    venv = VecNormalize(make_native_vec_env("Drubble-v0", n_envs=int(cfg["n_envs"]), seed=0))
    model = PPO(policy, venv, device="cpu", seed=0, **kwargs)
    model.learn(total_timesteps=model.n_steps * venv.num_envs)
    return model


def gradient_times(rounds: int) -> None:
    """Seconds of one PPO update on the same rollout, torch on 1 and on 2 threads."""
    import torch

    from train.sb3.config import load_hyperparams

    cfg, _ = load_hyperparams("Drubble-v0")
    model = _entry_model(dict(cfg, policy="MlpPolicy"))
    venv = model.get_env()
    samples = model.n_steps * venv.num_envs
    print(f"load average {os.getloadavg()[0]:.2f}; one update = {model.n_epochs} epochs over "
          f"{samples} samples in minibatches of {model.batch_size}")
    best = {1: float("inf"), 2: float("inf")}
    state = copy.deepcopy(model.policy.state_dict())
    optimizer = copy.deepcopy(model.policy.optimizer.state_dict())
    for _ in range(rounds):
        for threads in (1, 2):
            torch.set_num_threads(threads)
            model.policy.load_state_dict(state)  # every update starts from the same weights
            model.policy.optimizer.load_state_dict(optimizer)
            model._current_progress_remaining = 1.0  # the schedules' starting values
            t0 = time.perf_counter()
            model.train()
            best[threads] = min(best[threads], time.perf_counter() - t0)
    print("| torch threads | s per update | s per 1,000 samples |")
    print("|---|---|---|")
    for threads, sec in best.items():
        print(f"| {threads} | {sec:.3f} | {1000 * sec / samples:.4f} |")
    print(f"ratio 2 threads / 1 thread: {best[2] / best[1]:.2f}; "
          f"load average after: {os.getloadavg()[0]:.2f}")
    venv.close()


def symmetric_gradient_ratio(rounds: int) -> None:
    """Seconds of one PPO update with MlpPolicy and with MirrorSymmetricPolicy."""
    from train.sb3.config import load_hyperparams

    cfg, _ = load_hyperparams("Drubble-v0")
    models = {name: _entry_model(dict(cfg, policy=name))
              for name in ("MlpPolicy", "MirrorSymmetricPolicy")}
    best = dict.fromkeys(models, float("inf"))
    for _ in range(rounds):
        for name, model in models.items():
            model._current_progress_remaining = 1.0
            t0 = time.perf_counter()
            model.train()
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"load average {os.getloadavg()[0]:.2f}; one update = {cfg['n_epochs']} epochs over "
          f"{cfg['n_envs'] * cfg['n_steps']} samples in minibatches of {cfg['batch_size']}")
    for name, sec in best.items():
        print(f"{name}: {sec:.3f} s per update")
    print(f"ratio MirrorSymmetricPolicy / MlpPolicy: "
          f"{best['MirrorSymmetricPolicy'] / best['MlpPolicy']:.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, nargs="+", default=[8, 64])
    p.add_argument("--samples", type=int, default=16384, help="env-steps per measurement")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--numba-threads", type=int, default=1, help="0: numba's default")
    p.add_argument("--gradient", action="store_true",
                   help="time PPO's update on torch 1 vs 2 threads instead of the rollout")
    p.add_argument("--symmetric", action="store_true",
                   help="time PPO's update with MlpPolicy vs MirrorSymmetricPolicy")
    args = p.parse_args(argv)

    import numba
    import torch

    torch.set_num_threads(1)
    if args.numba_threads > 0:
        numba.set_num_threads(min(args.numba_threads, numba.config.NUMBA_NUM_THREADS))
    if args.gradient:
        gradient_times(args.rounds)
        return 0
    if args.symmetric:
        symmetric_gradient_ratio(args.rounds)
        return 0
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import drubble_gym  # noqa: F401
    from train.sb3.vec_env import make_native_vec_env

    arch = {"net_arch": {"pi": [128, 128], "vf": [256, 256]}, "log_std_init": -1.0}
    print(f"load average {os.getloadavg()[0]:.2f}, numba threads {numba.get_num_threads()}, "
          f"torch threads 1, {args.samples} env-steps per measurement, best of {args.rounds}")
    print("| envs | DummyVecEnv (steps/s) | adapter (steps/s) | ratio |")
    print("|---|---|---|---|")
    for n in args.envs:
        dummy = VecNormalize(make_vec_env("Drubble-v0", n_envs=n, seed=0,
                                          vec_env_cls=DummyVecEnv))
        native = VecNormalize(make_native_vec_env("Drubble-v0", n_envs=n, seed=0))
        model = PPO("MlpPolicy", native, n_steps=8, device="cpu", seed=0, policy_kwargs=arch)
        steps = max(args.samples // n, 20)
        best = {"dummy": 0.0, "native": 0.0}
        for _ in range(args.rounds):
            best["dummy"] = max(best["dummy"], rollout_rate(model, dummy, steps))
            best["native"] = max(best["native"], rollout_rate(model, native, steps))
        print(f"| {n} | {best['dummy']:,.0f} | {best['native']:,.0f} | "
              f"{best['native'] / best['dummy']:.2f}× |")
        dummy.close()
        native.close()
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
