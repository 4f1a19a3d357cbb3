"""Where a trained Drubble-v0 policy holds the seat, against LQR, with and without noise.

For each run folder, and for LQR on the same starts ``reset(seed=s)``, ``s = 0..N-1``
(one native vector env): the mean return, the mean reward per step once settled
(steps from ``--settled`` on), the mean held state (x, y, l, theta over those steps),
and the mean return when Gaussian noise of the policy's own standard deviations
(``exp(log_std)`` of the run's final model, times ``--noise`` factors) is added to
every action, as in training. LQR gets the very same noise draws.

    python benchmarks/held_posture.py RUN [RUN ...] [--seeds 100] [--noise 1 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's train/

import drubble_gym  # noqa: E402,F401 - registers the envs
from drubble_gym.controllers import LQRController  # noqa: E402
from train.policies.load import load_run_policy  # noqa: E402


def rollout(act, seeds: list[int], noise_std: np.ndarray | None, settled: int
            ) -> tuple[float, float, np.ndarray]:
    """One episode from each seed; the noise draws are the same for every controller."""
    env = gym.make_vec("Drubble-v0", num_envs=len(seeds))
    obs, _ = env.reset(seed=seeds)
    rng = np.random.default_rng(0)
    returns = np.zeros(len(seeds))
    done = np.zeros(len(seeds), dtype=bool)
    rewards, held = [], []
    t = 0
    while not done.all():
        action = np.asarray(act(obs), dtype=np.float64)
        if noise_std is not None:
            action = action + noise_std * rng.standard_normal(action.shape)
        obs, reward, terminated, truncated, _ = env.step(np.clip(action, -1.0, 1.0))
        returns += reward * ~done
        if t >= settled:
            rewards.append(reward[~done])
            held.append(obs[~done, :4])
        done |= terminated | truncated
        t += 1
    env.close()
    return float(returns.mean()), float(np.concatenate(rewards).mean()), \
        np.concatenate(held).mean(axis=0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--seeds", type=int, default=100)
    p.add_argument("--settled", type=int, default=100, help="steps before the held posture")
    p.add_argument("--noise", type=float, nargs="*", default=[1.0, 2.0])
    args = p.parse_args(argv)
    seeds = list(range(args.seeds))
    lqr = LQRController.from_env(gym.make("Drubble-v0").unwrapped)

    def lqr_act(obs):
        return np.stack([lqr.act(o) for o in obs])

    print("| controller | noise | return | reward per step once settled | held x, y, l, theta |")
    print("|---|---|---|---|---|")
    for run in args.runs:
        policy = load_run_policy(run)
        if policy.model.policy.use_sde:  # state-dependent noise: no fixed deviations to add
            print(f"| ({run} explores with gSDE: no noise rows) | | | | |")
            std, factors = None, [0.0]
        else:
            std = np.exp(policy.model.policy.log_std.detach().numpy().astype(np.float64))
            factors = [0.0, *args.noise]
        for name, act in ((str(run), policy.act), ("LQR", lqr_act)):
            for k in factors:
                ret, per_step, held = rollout(act, seeds, k * std if k else None, args.settled)
                print(f"| {name} | {k:g} x exp(log_std) | {ret:.2f} | {per_step:.5f} | "
                      f"{', '.join(f'{v:.3f}' for v in held)} |")
        if std is not None:
            print(f"| ({run}: exp(log_std) = {', '.join(f'{s:.3f}' for s in std)}) | | | | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
