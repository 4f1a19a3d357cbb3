"""The portable (numpy) policy's time per action on one state, against LQR's ``act``.

    python benchmarks/bench_portable.py [--run RUN] [--rounds 7] [--calls 20000]

Times ``act(obs)`` on one state at a time for three controllers side by side in
one process, interleaved in rounds so that all see the same machine load: the
LQR controller of ``Drubble-v0``, the exported default-entry policy
(:class:`drubble_gym.controllers.PortablePolicy`) and, for reference, the torch
policy it was exported from (``PolicyController``/``RunPolicy``, torch on one
thread). The states are 1,000 observations recorded from rollouts of the torch
policy, cycled through. Prints each controller's median µs per action over the
rounds and the median of the rounds' ratios to LQR, the same of the best (fastest)
round, and the load average; then the two controllers' time per ``act`` as the
benchmark runner measures it for the leaderboard's ``act`` column
(``CheckedController`` over ``--episodes`` episodes).

Without ``--run``, the policy has the default entry's shape (``train/hyperparams/
ppo.yml``, ``Drubble-v0``: ``MirrorSymmetricPolicy`` with its ``policy_kwargs``,
``VecNormalize`` statistics of the recorded observations) and untrained weights:
time per action does not depend on the weights. With ``--run RUN`` (a run folder
of ``python -m train``), that run's policy is exported and timed, and the
largest difference between its exported and torch actions on ``--check``
recorded observations is printed too, and for SB3 PPO runs both against the torch
policy's own modules run in float64 (the network without float32 rounding).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import drubble_gym  # noqa: E402, F401
from drubble_gym.controllers import LQRController, PortablePolicy  # noqa: E402


def recorded_observations(act, n: int, seed: int = 0, noise: float = 0.3) -> np.ndarray:
    """``n`` observations of ``act`` plus Gaussian action noise in ``Drubble-v0``."""
    env = gym.make("Drubble-v0")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    seen = []
    while len(seen) < n:
        seen.append(obs)
        action = np.clip(act(obs) + rng.normal(0.0, noise, 4), -1.0, 1.0).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + len(seen))
    return np.asarray(seen, dtype=np.float32)


def default_entry_policy(folder: Path):
    """``(torch controller, portable policy)`` of the default entry's shape, untrained."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from drubble_gym.controllers import PolicyController
    from train.policies.export import export_model
    from train.sb3.symmetry import MirrorSymmetricPolicy, mirror_policy_kwargs

    entry = yaml.safe_load((ROOT / "train" / "hyperparams" / "ppo.yml").read_text())["Drubble-v0"]
    assert entry["policy"] == "MirrorSymmetricPolicy", entry["policy"]
    env = gym.make("Drubble-v0")
    kwargs = {**entry["policy_kwargs"], **mirror_policy_kwargs(env)}
    model = PPO(MirrorSymmetricPolicy, env, policy_kwargs=kwargs, device="cpu")
    lqr = LQRController.from_env(env)
    obs = recorded_observations(lqr.act, 5000)
    vn = VecNormalize(DummyVecEnv([lambda: gym.make("Drubble-v0")]), norm_reward=False,
                      training=False)
    vn.obs_rms.mean, vn.obs_rms.var = obs.mean(axis=0), obs.var(axis=0)
    model.policy.set_normalization(vn.obs_rms.mean, np.sqrt(vn.obs_rms.var + vn.epsilon))
    torch_policy = PolicyController(model, vn)
    path = export_model(model, folder / "policy.npz", vn, env_id="Drubble-v0",
                        controller=torch_policy)
    print(f"default entry: {entry['policy']} {entry['policy_kwargs']} (untrained)")
    return torch_policy, PortablePolicy.load(path)


def exact_actions(torch_policy, obs: np.ndarray) -> np.ndarray | None:
    """The deterministic actions of an SB3 PPO run's torch policy (``MlpPolicy`` or
    ``MirrorSymmetricPolicy``) computed in float64 from its own modules (a float64 copy
    of them): the network's function without torch's float32 rounding, clipped to the
    action bounds. None for other policies."""
    import copy

    import torch

    from train.sb3.symmetry import MirrorSymmetricPolicy

    policy, vecnormalize = torch_policy.model.policy, torch_policy.vecnormalize
    if type(policy).__name__ not in ("ActorCriticPolicy", "MirrorSymmetricPolicy"):
        return None
    double = copy.deepcopy(policy).double()
    x = obs.astype(np.float64)
    if vecnormalize is not None:
        x = np.clip((x - vecnormalize.obs_rms.mean)
                    / np.sqrt(vecnormalize.obs_rms.var + vecnormalize.epsilon),
                    -vecnormalize.clip_obs, vecnormalize.clip_obs)
    x = torch.as_tensor(x)

    def mean(o):
        return double.action_net(double.mlp_extractor.forward_actor(o))

    with torch.no_grad():
        if isinstance(policy, MirrorSymmetricPolicy):
            actions = 0.5 * (mean(x) + double.action_signs * mean(double.mirror_observation(x)))
        else:
            actions = mean(x)
    space = torch_policy.model.action_space
    return np.clip(actions.numpy(), space.low, space.high)


def run_policy(run: Path, folder: Path, check: int):
    """``(torch controller, portable policy)`` of a run; prints their largest difference."""
    from train.policies.export import export_run, legacy_module_names
    from train.policies.load import load_run_policy

    with legacy_module_names():  # a run saved before train/ became subpackages
        torch_policy = load_run_policy(run)
    portable = PortablePolicy.load(export_run(run, folder / "policy.npz"))
    obs = recorded_observations(torch_policy.act, check, seed=1)
    expected = np.array([torch_policy.act(o) for o in obs])
    one = np.array([portable.act(o) for o in obs])
    print(f"run {run}: {portable.describe()}")
    print(f"largest |exported - torch| on {len(obs)} recorded observations: "
          f"{np.abs(one - expected).max():.3g} one by one, "
          f"{np.abs(portable.act(obs) - expected).max():.3g} as one batch")
    exact = exact_actions(torch_policy, obs)
    if exact is not None:
        batched = np.asarray(torch_policy.model.predict(
            torch_policy.vecnormalize.normalize_obs(obs) if torch_policy.vecnormalize else obs,
            deterministic=True)[0])
        print("against the torch policy's modules in float64: exported "
              f"{np.abs(one - exact).max():.3g}, torch (float32) "
              f"{np.abs(expected - exact).max():.3g}; torch one by one against torch as one "
              f"batch {np.abs(expected - batched).max():.3g}")
    return torch_policy, portable


def time_per_call(act, states: np.ndarray, calls: int) -> float:
    """µs per ``act(state)``, cycling through ``states``."""
    n = len(states)
    t0 = time.perf_counter()
    for i in range(calls):
        act(states[i % n])
    return 1e6 * (time.perf_counter() - t0) / calls


def runner_time(controller, episodes: int) -> float:
    """µs per ``act`` as the benchmark runner times it (the leaderboard's ``act`` column),
    over ``episodes`` episodes of ``Drubble-v0`` from seeds 0, 1, ..."""
    from drubble_gym.benchmark.runner import CheckedController, run_episode

    env = gym.make("Drubble-v0")
    checked = CheckedController(controller, env.action_space)
    steps = sum(run_episode(env, checked, seed=s)["length"] for s in range(episodes))
    return 1e6 * checked.act_seconds / steps


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, default=None, help="a run folder of python -m train")
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--calls", type=int, default=20000, help="act calls per round (torch: 1/20)")
    p.add_argument("--episodes", type=int, default=10,
                   help="episodes of the benchmark runner's timing (0: none)")
    p.add_argument("--check", type=int, default=10000,
                   help="with --run: observations of the accuracy check")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        if args.run is None:
            torch_policy, portable = default_entry_policy(Path(tmp))
        else:
            torch_policy, portable = run_policy(args.run, Path(tmp), args.check)
    lqr = LQRController.from_env(gym.make("Drubble-v0"))
    states = recorded_observations(torch_policy.act, 1000, seed=2)
    timed = {"lqr": (lqr.act, args.calls), "portable": (portable.act, args.calls),
             "torch": (torch_policy.act, max(1, args.calls // 20))}
    for act, _ in timed.values():  # warm up
        time_per_call(act, states, 200)
    print(f"load average {os.getloadavg()[0]:.2f} before")
    times: dict[str, list[float]] = {name: [] for name in timed}
    for _ in range(args.rounds):
        for name, (act, calls) in timed.items():
            times[name].append(time_per_call(act, states, calls))
    print(f"load average {os.getloadavg()[0]:.2f} after; {args.rounds} rounds, "
          "median over rounds")
    print(f"{'controller':10s} {'µs/action':>10s} {'/ LQR':>8s} {'best round':>11s} "
          f"{'/ LQR':>8s}")
    for name, values in times.items():
        ratio = statistics.median(v / q for v, q in zip(values, times["lqr"]))
        print(f"{name:10s} {statistics.median(values):10.2f} {ratio:8.2f} "
              f"{min(values):11.2f} {min(values) / min(times['lqr']):8.2f}")
    if args.episodes:
        lqr_us = runner_time(lqr, args.episodes)
        portable_us = runner_time(portable, args.episodes)
        print(f"as the benchmark runner times act ({args.episodes} episodes each): LQR "
              f"{lqr_us:.2f} µs, portable {portable_us:.2f} µs ({portable_us / lqr_us:.2f}x); "
              f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
