"""Steps per second of Drubble-v0 against Gymnasium's classic-control envs.

Run: ``python benchmarks/bench_env.py``. Everything is measured side by side in
this one process (the machines are shared and noisy), rounds interleaved, and
the best round of each is kept; the ratios are what counts:

- ``gymnasium.make("Drubble-v0")`` random-action steps per second against
  ``Pendulum-v1`` (target: at least 1x) and ``Acrobot-v1`` (at least 2.5x);
- ``make_vec("Drubble-v0", num_envs=1024)`` env-steps per second (target: at
  least 3 million) against a ``sync`` vector of 64 Drubble envs (at least 100x
  per env-step);
- ``DrubbleJuggle-v0`` single-env steps per second against ``Pendulum-v1``
  (at least 0.8x) and its native vector env at N = 1024 (at least 1 million
  env-steps per second);
- each native vector env with observation noise and pushes on (drawn inside
  the compiled step) against the same env without them: the disturbed step
  should take at most 1.3x the clean one;
- each native vector env at N = 1024 against its bare integrator (the same
  RK4 steps, and for the juggle env the ball and seat impacts, over the same
  states in one parallel kernel, nothing else): the fraction of the
  integrator's rate the env keeps after observations, rewards, terminations,
  autoresets and infos (target: at least 80 %).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from numba import njit, prange

import drubble_gym  # noqa: F401  (registers the ids)
from drubble_gym import ball as bl
from drubble_gym import dynamics as dy


def single_env_rate(env_id: str, steps: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1000)]
    env.step(actions[0])  # compile / warm up outside the timing
    start = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(actions[i % 1000])
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


DISTURBANCES = {"observation_noise_std": 0.01, "push_rate": 2.0, "push_impulse": 20.0}


def vector_env_rate(num_envs: int, steps: int, mode: str | None,
                    env_id: str = "Drubble-v0", **env_kwargs) -> float:
    kwargs = {} if mode is None else {"vectorization_mode": mode}
    envs = gym.make_vec(env_id, num_envs=num_envs, **kwargs, **env_kwargs)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (16, num_envs, 4)).astype(np.float32)
    envs.step(actions[0])
    start = time.perf_counter()
    for i in range(steps):
        envs.step(actions[i % 16])
    elapsed = time.perf_counter() - start
    envs.close()
    return num_envs * steps / elapsed


@njit(parallel=True)
def _juggle_integrator(states, balls, Q, p, dt, substeps, half_width, inverse_mass, e):
    for n in prange(states.shape[0]):
        bl.step_kernel(states[n], balls[n], Q[n], p[n], dt, substeps, half_width, inverse_mass, e)


def integrator_rate(env_id: str, num_envs: int, steps: int) -> float:
    """State-steps per second of the task's bare integrator from the vector env's starts."""
    envs = gym.make_vec(env_id, num_envs=num_envs)
    envs.reset(seed=0)
    task = envs.unwrapped.task
    states = envs.unwrapped.states
    p = np.ascontiguousarray(np.tile(task.params.vector, (num_envs, 1)))
    rng = np.random.default_rng(0)
    Q = rng.uniform(-1, 1, (num_envs, 4)) * task.params.q_max
    if env_id == "Drubble-v0":
        def step() -> None:
            dy.rk4_batch_kernel(states, Q, p, task.step_time, task.substeps)
    else:
        balls = envs.unwrapped.balls

        def step() -> None:
            _juggle_integrator(states, balls, Q, p, task.step_time, task.substeps,
                               task.seat_half_width, 1.0 / task.ball_mass, task.restitution)
    step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    elapsed = time.perf_counter() - start
    envs.close()
    return num_envs * steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=30_000)
    args = parser.parse_args()

    singles = {"Drubble-v0": [], "DrubbleJuggle-v0": [], "Pendulum-v1": [], "Acrobot-v1": [],
               "CartPole-v1": []}
    vectors = {"native N=1024": [], "sync N=64": [], "juggle native N=1024": [],
               "native N=1024 disturbed": [], "juggle native N=1024 disturbed": [],
               "integrator N=1024": [], "juggle integrator N=1024": []}
    for _ in range(args.rounds):
        for env_id in singles:
            singles[env_id].append(single_env_rate(env_id, args.steps))
        vectors["native N=1024"].append(vector_env_rate(1024, 300, None))
        vectors["sync N=64"].append(vector_env_rate(64, 300, "sync"))
        vectors["juggle native N=1024"].append(
            vector_env_rate(1024, 300, None, "DrubbleJuggle-v0"))
        vectors["native N=1024 disturbed"].append(
            vector_env_rate(1024, 300, None, "Drubble-v0", **DISTURBANCES))
        vectors["juggle native N=1024 disturbed"].append(
            vector_env_rate(1024, 300, None, "DrubbleJuggle-v0", **DISTURBANCES))
        vectors["integrator N=1024"].append(integrator_rate("Drubble-v0", 1024, 300))
        vectors["juggle integrator N=1024"].append(
            integrator_rate("DrubbleJuggle-v0", 1024, 300))
    best = {k: max(v) for k, v in {**singles, **vectors}.items()}

    print(f"{'env':<28}{'steps/s (best of ' + str(args.rounds) + ')':>26}")
    for name, rate in best.items():
        print(f"{name:<28}{rate:>26,.0f}")
    drubble = best["Drubble-v0"]
    print()
    print(f"Drubble-v0 / Pendulum-v1          : {drubble / best['Pendulum-v1']:6.2f}x"
          "  (target >= 1)")
    print(f"Drubble-v0 / Acrobot-v1           : {drubble / best['Acrobot-v1']:6.2f}x"
          "  (target >= 2.5)")
    print(f"Drubble-v0 / CartPole-v1          : {drubble / best['CartPole-v1']:6.2f}x")
    native = best["native N=1024"]
    print(f"native vector N=1024, env-steps/s : {native / 1e6:6.2f} M  (target >= 3 M)")
    print(f"native N=1024 / sync N=64 per step: {native / best['sync N=64']:6.1f}x"
          "  (target >= 100)")
    juggle = best["DrubbleJuggle-v0"]
    print(f"DrubbleJuggle-v0 / Pendulum-v1    : {juggle / best['Pendulum-v1']:6.2f}x"
          "  (target >= 0.8)")
    print(f"juggle native N=1024, env-steps/s : {best['juggle native N=1024'] / 1e6:6.2f} M"
          "  (target >= 1 M)")
    for env_name, bare in (("native N=1024", "integrator N=1024"),
                           ("juggle native N=1024", "juggle integrator N=1024")):
        print(f"{env_name + ' / its integrator':<34}: {100 * best[env_name] / best[bare]:5.1f} %"
              "  (target >= 80 %)")
    for name in ("native N=1024", "juggle native N=1024"):
        slowdown = best[name] / best[f"{name} disturbed"]
        print(f"{name + ', noise + pushes':<34}: {slowdown:6.2f}x the clean step's time"
              "  (target <= 1.3)")


if __name__ == "__main__":
    main()
