"""Policies learned from the Minari datasets, with d3rlpy: ``python -m train offline``.

- ``bc``: behaviour cloning (d3rlpy's ``BC``: a deterministic MLP policy fitted to the
  dataset's actions by mean squared error), by default on ``drubble/Drubble-v0/lqr-v0``,
  benchmarked against LQR.
- ``iql``: implicit Q-learning (d3rlpy's ``IQL``), an offline RL algorithm, by default on
  ``drubble/Drubble-v0/mixed-v0``, benchmarked against the dataset's behaviour policy.

The learned policy is benchmarked like any controller: mean return over the starts
``reset(seed=s)``, ``s = 0..eval_seeds-1`` (default 0..99, the benchmark's starts, which
the datasets built by ``python -m train datasets`` do not contain), against the reference
on the same starts. The model (``model.d3``, ``d3rlpy.load_learnable``) and ``result.json``
go to ``--out`` (default ``runs/offline/<algo>-<dataset name>``).

Build the dataset first (``python -m train datasets --only Drubble-v0/lqr``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from drubble_gym.controllers import LQRController
from train.profiles import episodes
from train.profiles.envs import BENCHMARK_SEEDS

__all__ = ["D3rlpyController", "evaluate", "load_mdp_dataset", "train"]

DEFAULT_DATASETS = {"bc": "drubble/Drubble-v0/lqr-v0", "iql": "drubble/Drubble-v0/mixed-v0"}
DEFAULT_STEPS = {"bc": 5_000, "iql": 15_000}
HIDDEN = [256, 256]


class D3rlpyController:
    """A d3rlpy algorithm's greedy action as a controller (``act(obs)``, ``reset()``)."""

    name = "d3rlpy"

    def __init__(self, algo: Any) -> None:
        self.algo = algo

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        a = self.algo.predict(np.asarray(obs, dtype=np.float32)[None])[0]
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def load_mdp_dataset(dataset_id: str) -> tuple[Any, Any]:
    """``(minari dataset, d3rlpy MDPDataset)`` of a local Minari dataset."""
    import minari
    from d3rlpy.dataset import MDPDataset

    if dataset_id not in minari.list_local_datasets():
        raise SystemExit(f"error: no local Minari dataset {dataset_id!r}; build it with "
                         "python -m train datasets")
    data = minari.load_dataset(dataset_id)
    obs, actions, rewards, terminals, timeouts = [], [], [], [], []
    for ep in data.iterate_episodes():
        obs.append(ep.observations[:-1])
        actions.append(ep.actions)
        rewards.append(ep.rewards)
        terminals.append(ep.terminations)
        timeouts.append(ep.truncations)
    mdp = MDPDataset(
        observations=np.concatenate(obs).astype(np.float32),
        actions=np.concatenate(actions).astype(np.float32),
        rewards=np.concatenate(rewards).astype(np.float32),
        terminals=np.concatenate(terminals).astype(np.float32),
        timeouts=np.concatenate(timeouts).astype(np.float32),
    )
    return data, mdp


def make_algo(kind: str, batch_size: int = 256) -> Any:
    """A d3rlpy ``BC`` or ``IQL`` on the CPU, standardized observations, [256, 256] MLPs."""
    import d3rlpy

    scaler = d3rlpy.preprocessing.StandardObservationScaler()
    encoder = d3rlpy.models.VectorEncoderFactory(hidden_units=HIDDEN)
    if kind == "bc":
        config = d3rlpy.algos.BCConfig(batch_size=batch_size, learning_rate=1e-3,
                                       observation_scaler=scaler, encoder_factory=encoder)
    elif kind == "iql":
        config = d3rlpy.algos.IQLConfig(batch_size=batch_size, observation_scaler=scaler,
                                        actor_encoder_factory=encoder,
                                        critic_encoder_factory=encoder,
                                        value_encoder_factory=encoder)
    else:
        raise ValueError(f"algorithm must be 'bc' or 'iql', got {kind!r}")
    return config.create(device="cpu")


def train(kind: str, dataset_id: str, steps: int, seed: int = 0) -> tuple[Any, Any, float]:
    """Fit ``kind`` on the dataset; return ``(algo, minari dataset, seconds)``."""
    import d3rlpy
    import torch

    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    torch.set_num_threads(1)
    d3rlpy.seed(seed)
    data, mdp = load_mdp_dataset(dataset_id)
    algo = make_algo(kind)
    started = time.perf_counter()
    algo.fit(mdp, n_steps=steps, n_steps_per_epoch=min(steps, 5000), show_progress=False,
             logger_adapter=d3rlpy.logging.NoopAdapterFactory(), save_interval=10**9)
    return algo, data, time.perf_counter() - started


def evaluate(env: Any, make: Any, seeds: range) -> dict[str, float]:
    """Mean and standard deviation of the return of ``make(index, seed)`` over ``seeds``."""
    returns = [episodes.run_episode(env, make(i, s), seed=s)["return"]
               for i, s in enumerate(seeds)]
    return {"mean": float(np.mean(returns)), "std": float(np.std(returns))}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m train offline", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("algo", choices=["bc", "iql"])
    parser.add_argument("--dataset", default=None,
                        help="Minari dataset id (default: bc: lqr-v0, iql: mixed-v0)")
    parser.add_argument("--steps", type=int, default=None,
                        help=f"gradient steps (default {DEFAULT_STEPS})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-seeds", type=int, default=BENCHMARK_SEEDS,
                        help="benchmark starts 0..N-1 (default 100)")
    parser.add_argument("--out", default=None, help="output folder")
    return parser


def run(args: argparse.Namespace) -> int:
    dataset_id = args.dataset or DEFAULT_DATASETS[args.algo]
    steps = args.steps or DEFAULT_STEPS[args.algo]
    algo, data, seconds = train(args.algo, dataset_id, steps, seed=args.seed)
    env = data.recover_environment()
    env_id = env.spec.id
    seeds = range(args.eval_seeds)
    learned = evaluate(env, lambda i, s: D3rlpyController(algo), seeds)
    result: dict[str, Any] = {
        "algo": args.algo, "dataset": dataset_id, "steps": steps, "seed": args.seed,
        "train_seconds": round(seconds, 1), "eval_seeds": f"0..{args.eval_seeds - 1}",
        "transitions": int(data.total_steps), "episodes": int(data.total_episodes),
        "dataset_mean_return": float(np.mean([np.sum(ep.rewards)
                                              for ep in data.iterate_episodes()])),
        "learned": learned,
    }
    if env_id == "Drubble-v0":
        from train.offline.datasets import MixedBehaviour

        result["lqr"] = evaluate(env, lambda i, s: LQRController.from_env(env), seeds)
        result["learned_over_lqr"] = learned["mean"] / result["lqr"]["mean"]
        if dataset_id.endswith("/mixed-v0"):
            result["behaviour"] = evaluate(env, lambda i, s: MixedBehaviour(env, i, s), seeds)
    out = Path(args.out or f"runs/offline/{args.algo}-{dataset_id.rsplit('/', 1)[-1]}")
    out.mkdir(parents=True, exist_ok=True)
    algo.save(str(out / "model.d3"))
    (out / "result.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0
