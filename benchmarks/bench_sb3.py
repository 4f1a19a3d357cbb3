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

``--limit`` measures the update against the machine's arithmetic limit, the way
``bench_dynamics.py`` measures the env's. It counts the floating-point
operations of one update of the ``Drubble-v0`` entry (its own policy,
``MirrorSymmetricPolicy``, unless ``--policy`` names another) from the policy's
``nn.Linear`` layers as one ``evaluate_actions`` call actually runs them
(forward hooks record each layer's rows per sample, so the mirror policy's
second pass, the mirrored observations in the same batch, counts as the rows
it adds). Convention: a layer of ``in`` inputs and ``out`` outputs costs
``2 in out`` operations per row forward (a multiply and an add per weight),
``2 in out`` backward for its weight gradient and another ``2 in out`` for its
input gradient when its input needs one (autograd skips it for the layers fed
the observation itself); biases, activations, the loss, the distribution and
the Adam step are not counted (elementwise, about 1 % of the count). Per
update: that per sample, times ``n_envs x n_steps`` samples, times
``n_epochs``. The machine's matmul rate, float32, on one and on two torch
threads: the very
GEMMs of one minibatch (per layer, ``x @ W.T`` forward, ``dy @ W`` and
``dy.T @ x`` backward, at ``batch_size`` times the layer's rows per sample),
and a 1024 x 1024 square GEMM as the peak. The update (timed as
``--gradient`` does) and the GEMMs alternate in one process, one thread then
two in every round, best of ``--rounds``; it prints, per thread count, the
update's seconds and achieved GFLOP/s and its fraction of either rate, and the
two-thread update's time against the one-thread one's.

    python benchmarks/bench_sb3.py --limit
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch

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


def _update_seconds(model, state: dict, optimizer: dict) -> float:
    """Seconds of one ``model.train()`` from the policy weights ``state`` and the
    optimizer state ``optimizer`` (every update starts from the same ones)."""
    model.policy.load_state_dict(state)
    model.policy.optimizer.load_state_dict(optimizer)
    model._current_progress_remaining = 1.0  # the schedules' starting values
    t0 = time.perf_counter()
    model.train()
    return time.perf_counter() - t0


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
            best[threads] = min(best[threads], _update_seconds(model, state, optimizer))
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


#: one layer as a call uses it: name, rows per sample, inputs, outputs, input needs a gradient
Layer = tuple[str, float, int, int, bool]


def linear_layers(module: torch.nn.Module, run: Callable[[], object],
                  samples: int) -> list[Layer]:
    """Every call of an ``nn.Linear`` of ``module`` during ``run()`` on ``samples``
    samples (grad enabled), in call order."""
    import torch

    calls: list[Layer] = []

    def recorder(name: str):
        def record(layer, inputs, output):
            x = inputs[0]
            calls.append((name, x.numel() / layer.in_features / samples,
                          layer.in_features, layer.out_features, x.requires_grad))
        return record

    handles = [m.register_forward_hook(recorder(name)) for name, m in module.named_modules()
               if isinstance(m, torch.nn.Linear)]
    try:
        with torch.enable_grad():
            run()
    finally:
        for handle in handles:
            handle.remove()
    return calls


def layer_flops(layer: Layer) -> tuple[float, float]:
    """Forward and backward operations per sample of one layer call (the module
    docstring's convention: 2 in out per row forward, as much for the weight
    gradient, as much again for the input gradient when the input needs one)."""
    _, rows, n_in, n_out, input_grad = layer
    gemm = 2.0 * rows * n_in * n_out
    return gemm, gemm * (2 if input_grad else 1)


def flops_per_sample(layers: list[Layer]) -> tuple[float, float]:
    """Forward and backward operations per sample of all the layer calls."""
    per_layer = [layer_flops(layer) for layer in layers]
    return sum(f for f, _ in per_layer), sum(b for _, b in per_layer)


def policy_layers(model) -> list[Layer]:
    """The layer calls of the PPO update's ``evaluate_actions``, on 64 samples of
    ``model``'s rollout buffer."""
    import torch

    buffer = model.rollout_buffer
    obs = torch.as_tensor(buffer.observations.reshape(-1, *model.observation_space.shape)[:64])
    actions = torch.as_tensor(buffer.actions.reshape(-1, *model.action_space.shape)[:64])
    return linear_layers(model.policy, lambda: model.policy.evaluate_actions(obs, actions),
                         obs.shape[0])


def minibatch_gemms(layers: list[Layer], batch: int) -> list[tuple[Callable, float]]:
    """The GEMMs of one minibatch of ``batch`` samples, as (call, operations): per
    layer the forward ``x @ W.T`` (with its bias), the weight gradient ``dy.T @ x``
    and, when the input needs one, the input gradient ``dy @ W``; float32."""
    import torch
    import torch.nn.functional as F

    gemms = []
    for _, rows, n_in, n_out, input_grad in layers:
        m = round(rows * batch)
        x, dy = torch.randn(m, n_in), torch.randn(m, n_out)
        w, b = torch.randn(n_out, n_in), torch.randn(n_out)
        ops = 2.0 * m * n_in * n_out
        gemms += [(lambda x=x, w=w, b=b: F.linear(x, w, b), ops),
                  (lambda x=x, dy=dy: dy.t() @ x, ops)]
        if input_grad:
            gemms.append((lambda w=w, dy=dy: dy @ w, ops))
    return gemms


def best_seconds(call: Callable, reps: int = 3) -> float:
    """Fastest of ``reps`` calls of ``call``, in seconds."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - t0)
    return best


def _print_layers(layers: list[Layer]) -> None:
    print("| layer | rows per sample | in × out | forward / backward FLOPs per sample |")
    print("|---|---|---|---|")
    for layer in layers:
        fwd, bwd = layer_flops(layer)
        print(f"| {layer[0]} | {layer[1]:g} | {layer[2]} × {layer[3]} | {fwd:,.0f} / {bwd:,.0f} |")


def learner_limit(rounds: int, policy: str | None, overrides: list[str] | None = None) -> None:
    """FLOPs of one PPO update of the entry (with ``overrides``, ``KEY=VALUE`` as
    ``python -m train --hyperparams`` reads them), the update's time, and the matmul rates
    (the update's own GEMM shapes and a square GEMM) on 1 and 2 torch threads,
    alternating."""
    import torch

    from train.sb3.config import load_hyperparams, parse_overrides

    cfg, _ = load_hyperparams("Drubble-v0")
    cfg.update(parse_overrides(overrides or []))
    model = _entry_model(dict(cfg, policy=policy or cfg["policy"]))
    layers = policy_layers(model)
    fwd, bwd = flops_per_sample(layers)
    samples = model.n_steps * model.get_env().num_envs
    update = (fwd + bwd) * samples * model.n_epochs
    print(f"load average {os.getloadavg()[0]:.2f}; {type(model.policy).__name__}, one update = "
          f"{model.n_epochs} epochs over {samples} samples in minibatches of {model.batch_size}")
    _print_layers(layers)
    print(f"per sample: {fwd:,.0f} forward + {bwd:,.0f} backward = {fwd + bwd:,.0f} FLOPs; "
          f"per update: {update / 1e9:.2f} GFLOP")
    gemms = minibatch_gemms(layers, model.batch_size)
    square = torch.randn(1024, 1024), torch.randn(1024, 1024)
    state = copy.deepcopy(model.policy.state_dict())
    optimizer = copy.deepcopy(model.policy.optimizer.state_dict())
    best = {threads: _limit_times(len(gemms)) for threads in LIMIT_THREADS}
    for _ in range(rounds):
        for threads in LIMIT_THREADS:
            torch.set_num_threads(threads)
            _time_limit_round(best[threads], model, state, optimizer, gemms, square)
    torch.set_num_threads(1)
    _print_limit(update, {threads: (times["update"],
                                    sum(ops for _, ops in gemms) / sum(times["gemms"]),
                                    2.0 * 1024**3 / times["square"])
                          for threads, times in best.items()})
    model.get_env().close()


#: torch thread counts ``--limit`` measures, alternating in one process
LIMIT_THREADS = (1, 2)


def _limit_times(n_gemms: int) -> dict:
    return {"update": float("inf"), "square": float("inf"), "gemms": [float("inf")] * n_gemms}


def _time_limit_round(times: dict, model, state, optimizer, gemms, square) -> None:
    """One round of ``--limit`` at the current thread count: the update, each of its
    minibatch GEMMs and the square GEMM, each kept at its best."""
    times["update"] = min(times["update"], _update_seconds(model, state, optimizer))
    times["gemms"] = [min(t, best_seconds(call)) for t, (call, _) in zip(times["gemms"], gemms)]
    times["square"] = min(times["square"], best_seconds(lambda: square[0] @ square[1]))


def _print_limit(update: float, rates: dict[int, tuple[float, float, float]]) -> None:
    """One table row per thread count: the update's seconds and rate, then its fraction
    of its own GEMMs' rate and of the square GEMM's (``rates[threads]`` = seconds of
    the update, the GEMMs' FLOP/s, the square GEMM's FLOP/s)."""
    print("| torch threads | the update (s) | GFLOP/s | its minibatch GEMMs (GFLOP/s) | "
          "fraction | 1024 × 1024 GEMM (GFLOP/s) | fraction |")
    print("|---|---|---|---|---|---|---|")
    for threads, (seconds, matched, square) in rates.items():
        achieved = update / seconds
        print(f"| {threads} | {seconds:.3f} | {achieved / 1e9:.1f} | {matched / 1e9:.1f} | "
              f"{100 * achieved / matched:.0f} % | {square / 1e9:.1f} | "
              f"{100 * achieved / square:.0f} % |")
    if len(rates) == 2:
        (s1, *_), (s2, *_) = rates.values()
        print(f"the update on 2 threads / on 1: {s2 / s1:.2f}×")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs", type=int, nargs="+", default=[8, 64])
    p.add_argument("--samples", type=int, default=16384, help="env-steps per measurement")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--numba-threads", type=int, default=1, help="0: numba's default")
    p.add_argument("--gradient", action="store_true",
                   help="time PPO's update on torch 1 vs 2 threads instead of the rollout")
    p.add_argument("--symmetric", action="store_true",
                   help="time PPO's update with MlpPolicy vs MirrorSymmetricPolicy")
    p.add_argument("--limit", action="store_true",
                   help="FLOPs of PPO's update against the matmul rate on 1 and 2 threads")
    p.add_argument("--policy", default=None,
                   help="with --limit: the policy instead of the entry's (e.g. MlpPolicy)")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE",
                   help="with --limit: overrides of the entry, as python -m train takes them")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)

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
    if args.limit:
        learner_limit(args.rounds, args.policy, args.hyperparams)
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
