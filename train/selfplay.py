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
    """An opponent drawn at every ``reset()``: with probability ``computer_share`` the
    ``computer`` controller, else a uniformly drawn policy of the pool."""

    def __init__(self, pool: list[Path], seed: int = 0, computer: Any = None,
                 computer_share: float = 0.0) -> None:
        if not 0.0 <= computer_share <= 1.0:
            raise ValueError(f"computer_share must be in [0, 1], got {computer_share}")
        if computer_share > 0.0 and computer is None:
            raise ValueError("computer_share > 0 needs a computer controller")
        self.pool = pool  # shared and appended to by the trainer
        self.rng = np.random.default_rng(seed)
        self.computer = computer
        self.computer_share = float(computer_share)
        self._loaded: dict[Path, PolicyController] = {}
        self.current: Any = None

    def reset(self) -> None:
        if self.computer_share > 0.0 and self.rng.random() < self.computer_share:
            self.current = self.computer
            self.current.reset()
            return
        path = self.pool[int(self.rng.integers(len(self.pool)))]
        if path not in self._loaded:
            self._loaded[path] = PolicyController(path)
        self.current = self._loaded[path]

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.current is None:
            self.reset()
        return self.current.act(obs)


def train(out: Path, timesteps: int, n_envs: int, join_every: int, seed: int,
          computer_share: float = 0.0, max_minutes: float | None = None,
          n_steps: int = 512) -> dict[str, Any]:
    """PPO against the pool (module docstring); stops after ``timesteps`` or, if given,
    ``max_minutes`` of wall-clock, whichever comes first. Returns what ``run.json`` holds."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    out.mkdir(parents=True, exist_ok=True)
    (out / "pool").mkdir(exist_ok=True)
    pool: list[Path] = []

    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes must be positive, got {max_minutes}")

    def make(i: int):
        def thunk() -> gym.Env:
            computer = _computer() if computer_share > 0.0 else None
            return gym.make(ENV_ID, opponent=PoolOpponent(pool, seed + i, computer,
                                                           computer_share))
        return thunk

    env = DummyVecEnv([make(i) for i in range(n_envs)])
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(256, n_steps * n_envs),
                gamma=0.995, seed=seed, verbose=0, device="cpu")
    first = out / "pool" / "snapshot_0.zip"
    model.save(first)
    pool.append(first)

    class JoinPool(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.updates = 0

        def _on_step(self) -> bool:
            return max_minutes is None or time.perf_counter() - t0 < 60.0 * max_minutes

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
           "timesteps_done": int(model.num_timesteps), "n_envs": n_envs,
           "join_every": join_every, "seed": seed, "n_steps": n_steps,
           "computer_share": computer_share,
           "max_minutes": max_minutes, "pool": [p.name for p in pool],
           "wall_clock_s": round(time.perf_counter() - t0, 1),
           "hyperparams": {"normalize": False}}
    (out / "run.json").write_text(json.dumps(run, indent=2))
    print(json.dumps(run))
    return run


def play_points(player: Any, opponent: Any, serves: int, server: int) -> dict[str, Any]:
    """``serves`` points (seeds ``0..serves-1``) served by ``server``, each played until a
    point is won or the rally becomes a let (``rally_time_limit`` without a point): points
    won by player 0 and by player 1, lets, and the rally lengths (seat contacts)."""
    env = gym.make(ENV_ID, opponent=opponent, points_to_win=1)
    won, lost, lets, rallies = 0, 0, 0, []
    for seed in range(serves):
        obs, _ = env.reset(seed=seed, options={"server": [server]})
        player.reset()
        rally = 0
        while True:
            obs, r, term, trunc, info = env.step(player.act(obs))
            rally = max(rally, info["rally_hits"])
            if info["let"] or term or trunc:
                break
        won += r > 0
        lost += r < 0
        lets += r == 0
        rallies.append(rally)
    return {"won": int(won), "lost": int(lost), "lets": int(lets), "served": serves,
            "rally_mean": float(np.mean(rallies)), "rally_max": int(np.max(rallies))}


def _computer(env_kwargs: dict | None = None):
    from drubble_gym.controllers.volley_ai import VolleyAIController

    return VolleyAIController.from_env(gym.make(ENV_ID, opponent="zero", **(env_kwargs or {})))


def computer(serves: int) -> list[dict[str, Any]]:
    """The computer player against itself, ``serves`` points from each side (printed as a
    Markdown table); returns the two :func:`play_points` results."""
    print("| server | won by player 0 | won by player 1 | won by the server | lets | "
          "mean rally (contacts) | max |")
    print("|---|---|---|---|---|---|---|")
    results = []
    for server in (0, 1):
        res = play_points(_computer(), _computer(), serves, server)
        by_server = res["won"] if server == 0 else res["lost"]
        print(f"| player {server} | {res['won']} | {res['lost']} | {by_server}/{serves} | "
              f"{res['lets']} | {res['rally_mean']:.1f} | {res['rally_max']} |")
        results.append(res)
    return results


def _elo(names: list[str], results: dict[tuple[int, int], float], rounds: int = 200) -> list[float]:
    """Elo ratings (mean 1000) fitted to the pairwise point shares by repeated updates."""
    ratings = np.full(len(names), 1000.0)
    for _ in range(rounds):
        for (i, j), share in results.items():
            expected = 1.0 / (1.0 + 10 ** ((ratings[j] - ratings[i]) / 400.0))
            ratings[i] += 8.0 * (share - expected)
            ratings[j] -= 8.0 * (share - expected)
    return list(ratings - ratings.mean() + 1000.0)


def _evenly_spaced(items: list[Any], most: int | None) -> list[Any]:
    """At most ``most`` of ``items``, evenly spaced, the first and last kept (all if None)."""
    if most is None or len(items) <= most:
        return list(items)
    if most < 2:
        raise ValueError(f"pool_max must be at least 2, got {most}")
    picks = np.linspace(0, len(items) - 1, most).round().astype(int)
    return [items[k] for k in sorted(set(picks.tolist()))]


def benchmark(run: Path, serves: int, pool_serves: int,
              pool_max: int | None = None) -> dict[str, Any]:
    """The run's final policy against the computer player, random and zero opponents
    (``serves`` points from each side), and the pool's round-robin (``pool_serves`` from
    each side a pair, at most ``pool_max`` snapshots) with Elo ratings. Writes
    ``benchmark.md``, ``elo.md`` and ``elo.png`` into the run; returns the figures."""
    from drubble_gym.controllers import RandomController, ZeroController

    if not (run / "model.zip").is_file():
        raise ValueError(f"{run} is not a self-play run folder (no model.zip)")
    policy = PolicyController(run / "model.zip")
    lines = [f"| opponent | points won (of {2 * serves}) | lost | lets | serving | receiving "
             f"| mean rally (contacts) |", "|---|---|---|---|---|---|---|"]
    against: dict[str, dict[str, Any]] = {}
    for name, opponent in (("computer player", "game_ai"), ("random", RandomController()),
                           ("zero", ZeroController())):
        a = play_points(policy, opponent, serves, 0)
        b = play_points(policy, opponent, serves, 1)
        won = a["won"] + b["won"]
        against[name] = {"won": won, "lost": a["lost"] + b["lost"],
                         "lets": a["lets"] + b["lets"], "serving": a["won"],
                         "receiving": b["won"], "points": 2 * serves}
        lines.append(f"| {name} | {won} ({won / (2 * serves):.0%}) | {a['lost'] + b['lost']} | "
                     f"{a['lets'] + b['lets']} | {a['won']}/{serves} | {b['won']}/{serves} | "
                     f"{(a['rally_mean'] + b['rally_mean']) / 2:.1f} |")
    (run / "benchmark.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    snapshots = sorted((run / "pool").glob("snapshot_*.zip"),
                       key=lambda p: int(p.stem.split("_")[1]))
    snapshots = _evenly_spaced(snapshots, None if pool_max is None else pool_max - 1)
    names = [p.stem for p in snapshots] + ["final"]
    players = [PolicyController(p) for p in snapshots] + [policy]
    results: dict[tuple[int, int], float] = {}
    for i in range(len(players)):
        for j in range(i + 1, len(players)):
            games = [play_points(players[i], players[j], pool_serves, s) for s in (0, 1)]
            results[i, j] = sum(g["won"] + 0.5 * g["lets"] for g in games) / (2 * pool_serves)
    ratings = _elo(names, results)
    if not math.isfinite(sum(ratings)):
        raise RuntimeError("non-finite Elo ratings")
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
    plt.close(fig)
    print(f"wrote {run / 'benchmark.md'}, {run / 'elo.md'} and {run / 'elo.png'}")
    return {"against": against, "elo": dict(zip(names, ratings)), "pairs": results}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m train.selfplay",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train")
    t.add_argument("--env", choices=[ENV_ID], default=ENV_ID, help="the only self-play env")
    t.add_argument("--out", type=Path, default=Path("runs/volley_selfplay"))
    t.add_argument("--timesteps", type=int, default=200_000)
    t.add_argument("--n-envs", type=int, default=8)
    t.add_argument("--join-every", type=int, default=5, help="PPO updates between snapshots")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--computer-share", type=float, default=0.0,
                   help="share of episodes played against the computer player")
    t.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget")
    t.add_argument("--n-steps", type=int, default=512, help="PPO rollout steps per env")
    b = sub.add_parser("benchmark")
    b.add_argument("--env", choices=[ENV_ID], default=ENV_ID, help="the only self-play env")
    b.add_argument("--policy", type=Path, required=True, help="the run folder")
    b.add_argument("--serves", type=int, default=100)
    b.add_argument("--pool-serves", type=int, default=10)
    b.add_argument("--pool-max", type=int, default=None,
                   help="at most this many players in the round-robin (evenly spaced)")
    c = sub.add_parser("computer")
    c.add_argument("--serves", type=int, default=100)
    args = parser.parse_args(argv)
    if args.command == "train":
        train(args.out, args.timesteps, args.n_envs, args.join_every, args.seed,
              args.computer_share, args.max_minutes, args.n_steps)
    elif args.command == "benchmark":
        benchmark(args.policy, args.serves, args.pool_serves, args.pool_max)
    else:
        computer(args.serves)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
