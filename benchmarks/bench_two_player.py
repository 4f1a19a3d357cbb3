"""Two-player step cost as a ratio against DrubbleJuggle-v0, measured side by side.

    python benchmarks/bench_two_player.py [--steps 3000] [--num-envs 16]

Single env: ``step_both`` with zero actions (no controller in the loop) against
the juggle env's ``step``; vector env: ``step_both`` of the native vector env
against the juggle's native vector env. The envs are interleaved in rounds so
that all see the same machine load. Under zero actions the juggle's ball drops
within a few seconds, so its figures include its (autoreset) starts, while a
Volley point is not an episode end; ``Drubble-v0`` (the stool alone, which the
zero action never drops) is timed beside them as a reference without resets.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import drubble_gym  # noqa: F401

#: The references: the one-player envs, stepped with ``step``.
ONE_PLAYER = ("juggle", "stool")


def _time(step, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    zero = np.zeros(4, np.float32)
    zeros = np.zeros((args.num_envs, 4), np.float32)
    singles = {"juggle": gym.make("DrubbleJuggle-v0").unwrapped,
               "stool": gym.make("Drubble-v0").unwrapped}
    singles["volley"] = gym.make("DrubbleVolley-v0", opponent=None).unwrapped
    singles["double"] = gym.make("DrubbleDouble-v0", partner=None).unwrapped
    vectors = {"juggle": gym.make_vec("DrubbleJuggle-v0", num_envs=args.num_envs),
               "stool": gym.make_vec("Drubble-v0", num_envs=args.num_envs)}
    vectors["volley"] = gym.make_vec("DrubbleVolley-v0", num_envs=args.num_envs, opponent=None)
    vectors["double"] = gym.make_vec("DrubbleDouble-v0", num_envs=args.num_envs, partner=None)

    def single_step(name, env):
        def step():
            out = env.step(zero) if name in ONE_PLAYER else env.step_both(zero, zero)
            if out[2] or out[3]:
                env.reset()
        return step

    def vector_step(name, env):
        return (lambda: env.step(zeros)) if name in ONE_PLAYER else (
            lambda: env.step_both(zeros, zeros))

    for env in [*singles.values(), *vectors.values()]:
        env.reset(seed=0)
    totals = {(kind, name): 0.0 for kind in ("single", "vector") for name in singles}
    for name, env in singles.items():  # compile and warm up
        _time(single_step(name, env), 50)
        _time(vector_step(name, vectors[name]), 20)
    for _ in range(args.rounds):
        for name in singles:
            totals["single", name] += _time(single_step(name, singles[name]), args.steps)
            totals["vector", name] += _time(vector_step(name, vectors[name]),
                                            args.steps // args.num_envs)
    print("| form | env | µs per env step | ratio to juggle |\n|---|---|---|---|")
    for kind in ("single", "vector"):
        n = args.steps * args.rounds if kind == "single" else \
            (args.steps // args.num_envs) * args.rounds * args.num_envs
        for name in singles:
            us = 1e6 * totals[kind, name] / n
            ratio = totals[kind, name] / totals[kind, "juggle"]
            print(f"| {kind}{'' if kind == 'single' else f' ({args.num_envs})'} | {name} | "
                  f"{us:.1f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
