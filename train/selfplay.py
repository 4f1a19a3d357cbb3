"""Self-play training and the point benchmark for DrubbleVolley-v0.

    python -m train.selfplay train --timesteps 200000 --out runs/volley_selfplay
    python -m train.selfplay benchmark --policy runs/volley_selfplay --serves 100
    python -m train.selfplay computer --serves 100

``train``: SB3 PPO against a pool of its own past snapshots. The pool starts
with the untrained policy; every env samples its opponent from the pool at
every episode (:class:`PoolOpponent`); every ``--join-every`` PPO updates the
latest policy is saved into ``<out>/pool/`` and joins the pool. The run folder
holds ``model.zip``, ``run.json`` and ``pool/snapshot_<k>.zip``.

``benchmark``: points a policy wins over ``--serves`` serves from each side
(one point per episode: ``points_to_win=1``, seeds ``0..serves-1``) against
the computer player, a random and a zero opponent, and a round-robin of the
pool's snapshots with Elo ratings (``elo.md`` and ``elo.png`` in the run).

``computer``: the computer player against itself: points won by the server
and by player 0 from each serving side, and the rally lengths (seat contacts).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import drubble_gym  # noqa: F401
from drubble_gym.controllers.policy import PolicyController

ENV_ID = "DrubbleVolley-v0"


class PoolOpponent:
    """An opponent drawn from a pool of saved policies at every ``reset()``."""

    def __init__(self, pool: list[Path], seed: int = 0) -> None:
        self.pool = pool  # shared and appended to by the trainer
        self.rng = np.random.default_rng(seed)
        self._loaded: dict[Path, PolicyController] = {}
        self.current: PolicyController | None = None

    def reset(self) -> None:
        path = self.pool[int(self.rng.integers(len(self.pool)))]
        if path not in self._loaded:
            self._loaded[path] = PolicyController(path)
        self.current = self._loaded[path]

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.current is None:
            self.reset()
        return self.current.act(obs)


def train(out: Path, timesteps: int, n_envs: int, join_every: int, seed: int) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    out.mkdir(parents=True, exist_ok=True)
    (out / "pool").mkdir(exist_ok=True)
    pool: list[Path] = []

    def make(i: int):
        return lambda: gym.make(ENV_ID, opponent=PoolOpponent(pool, seed + i))

    env = DummyVecEnv([make(i) for i in range(n_envs)])
    model = PPO("MlpPolicy", env, n_steps=512, batch_size=256, gamma=0.995, seed=seed,
                verbose=0, device="cpu")
    first = out / "pool" / "snapshot_0.zip"
    model.save(first)
    pool.append(first)

    class JoinPool(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.updates = 0

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            self.updates += 1
            if self.updates % join_every == 0:
                path = out / "pool" / f"snapshot_{len(pool)}.zip"
                self.model.save(path)
                pool.append(path)

    env.seed(seed)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=JoinPool())
    model.save(out / "model.zip")
    run = {"env_id": ENV_ID, "algo": "PPO", "self_play": True, "timesteps": timesteps,
           "n_envs": n_envs, "join_every": join_every, "seed": seed,
           "pool": [p.name for p in pool], "wall_clock_s": round(time.perf_counter() - t0, 1),
           "hyperparams": {"normalize": False}}
    (out / "run.json").write_text(json.dumps(run, indent=2))
    print(json.dumps(run))


def play_points(player: Any, opponent: Any, serves: int, server: int) -> dict[str, Any]:
    """``serves`` single-point games (seeds 0..serves-1) served by ``server``: points won by
    player 0 and the rally lengths (seat contacts)."""
    env = gym.make(ENV_ID, opponent=opponent, points_to_win=1)
    won, rallies = 0, []
    for seed in range(serves):
        obs, _ = env.reset(seed=seed, options={"server": [server]})
        player.reset()
        rally = 0
        while True:
            obs, r, term, trunc, info = env.step(player.act(obs))
            rally = max(rally, info["rally_hits"])
            if term or trunc:
                break
        won += r > 0
        rallies.append(rally)
    return {"won": int(won), "served": serves, "rally_mean": float(np.mean(rallies)),
            "rally_max": int(np.max(rallies))}


def _computer(env_kwargs: dict | None = None):
    from drubble_gym.controllers.volley_ai import VolleyAIController

    return VolleyAIController.from_env(gym.make(ENV_ID, opponent="zero", **(env_kwargs or {})))


def computer(serves: int) -> None:
    print("| server | points won by player 0 | by the server | mean rally (contacts) | max |")
    print("|---|---|---|---|---|")
    for server in (0, 1):
        res = play_points(_computer(), _computer(), serves, server)
        by_server = res["won"] if server == 0 else serves - res["won"]
        print(f"| player {server} | {res['won']}/{serves} | {by_server}/{serves} | "
              f"{res['rally_mean']:.1f} | {res['rally_max']} |")


def _elo(names: list[str], results: dict[tuple[int, int], float], rounds: int = 200) -> list[float]:
    """Elo ratings (mean 1000) fitted to the pairwise point shares by repeated updates."""
    ratings = np.full(len(names), 1000.0)
    for _ in range(rounds):
        for (i, j), share in results.items():
            expected = 1.0 / (1.0 + 10 ** ((ratings[j] - ratings[i]) / 400.0))
            ratings[i] += 8.0 * (share - expected)
            ratings[j] -= 8.0 * (share - expected)
    return list(ratings - ratings.mean() + 1000.0)


def benchmark(run: Path, serves: int, pool_serves: int) -> None:
    from drubble_gym.controllers import RandomController, ZeroController

    policy = PolicyController(run / "model.zip")
    print(f"| opponent | points won (of {2 * serves}) | serving | receiving | mean rally |")
    print("|---|---|---|---|---|")
    for name, opponent in (("computer player", "game_ai"), ("random", RandomController()),
                           ("zero", ZeroController())):
        a = play_points(policy, opponent, serves, 0)
        b = play_points(policy, opponent, serves, 1)
        print(f"| {name} | {a['won'] + b['won']} ({(a['won'] + b['won']) / (2 * serves):.0%}) | "
              f"{a['won']}/{serves} | {b['won']}/{serves} | "
              f"{(a['rally_mean'] + b['rally_mean']) / 2:.1f} |")
    snapshots = sorted((run / "pool").glob("snapshot_*.zip"),
                       key=lambda p: int(p.stem.split("_")[1]))
    names = [p.stem for p in snapshots] + ["final"]
    players = [PolicyController(p) for p in snapshots] + [policy]
    results: dict[tuple[int, int], float] = {}
    for i in range(len(players)):
        for j in range(i + 1, len(players)):
            won = sum(play_points(players[i], players[j], pool_serves, s)["won"] for s in (0, 1))
            results[i, j] = won / (2 * pool_serves)
    ratings = _elo(names, results)
    lines = ["| player | Elo |", "|---|---|"] + [f"| {n} | {r:.0f} |"
                                                 for n, r in zip(names, ratings)]
    (run / "elo.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot(range(len(names)), ratings, "o-")
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right")
    ax.set_ylabel("Elo")
    ax.set_title(f"Round-robin of the pool ({2 * pool_serves} serves a pair)")
    fig.tight_layout()
    fig.savefig(run / "elo.png", dpi=100)
    print(f"wrote {run / 'elo.md'} and {run / 'elo.png'}")
    if not math.isfinite(sum(ratings)):
        raise RuntimeError("non-finite Elo ratings")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m train.selfplay",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("--out", type=Path, default=Path("runs/volley_selfplay"))
    t.add_argument("--timesteps", type=int, default=200_000)
    t.add_argument("--n-envs", type=int, default=8)
    t.add_argument("--join-every", type=int, default=5, help="PPO updates between snapshots")
    t.add_argument("--seed", type=int, default=0)
    b = sub.add_parser("benchmark")
    b.add_argument("--policy", type=Path, required=True, help="the run folder")
    b.add_argument("--serves", type=int, default=100)
    b.add_argument("--pool-serves", type=int, default=10)
    c = sub.add_parser("computer")
    c.add_argument("--serves", type=int, default=100)
    args = parser.parse_args(argv)
    if args.command == "train":
        train(args.out, args.timesteps, args.n_envs, args.join_every, args.seed)
    elif args.command == "benchmark":
        benchmark(args.policy, args.serves, args.pool_serves)
    else:
        computer(args.serves)


if __name__ == "__main__":
    main()
