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
- each native vector env at N = 1024 with every disturbance keyword a range
  (each episode drawing its levels at reset) against the same keywords fixed at
  their ranges' midpoints: the randomized step should take at most 1.3x the
  fixed one (``--only-randomized`` prints this comparison alone);
- each native vector env at N = 1024 against its bare integrator (the same
  RK4 steps, and for the juggle env the ball and seat impacts, on the very
  states and inputs the env's run went through, recorded, in one parallel
  kernel and nothing else; see :class:`EnvAndIntegrator`): the fraction of the
  integrator's rate the env keeps after actions, observations, rewards,
  terminations, autoresets and infos (target: at least 80 %); run with one
  numba thread (``NUMBA_NUM_THREADS=1``) for the steady single-core figure.

``--only-integrator`` prints the last comparison alone; ``--reference DIR``
adds, side by side in the same process, the vector and single envs of another
copy of the package (``DIR/drubble_gym``, e.g. the previous release from
``git archive <commit> drubble_gym | tar -x -C DIR``).
"""

from __future__ import annotations

import argparse
import copy
import importlib
import importlib.util
import math
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from numba import njit, prange

import drubble_gym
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
#: Every disturbance keyword a range, each episode drawing its levels ...
RANDOMIZED = {"observation_noise_std": (0.0, 0.02), "push_rate": (0.0, 0.5),
              "push_impulse": (0.0, 25.0), "param_spread": (0.0, 0.3), "action_delay": (0, 4),
              "actuator_time_constant": (0.0, 0.1), "torque_noise_mul": (0.0, 0.1),
              "torque_noise_add": (0.0, 0.02)}
#: ... and the same keywords fixed at the ranges' midpoints.
MID_RANGE = {name: (low + high) // 2 if name == "action_delay" else (low + high) / 2
             for name, (low, high) in RANDOMIZED.items()}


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


VECTOR_CLASSES = {"Drubble-v0": ("drubble", "DrubbleVectorEnv"),
                  "DrubbleJuggle-v0": ("juggle", "DrubbleJuggleVectorEnv")}
SINGLE_CLASSES = {"Drubble-v0": ("drubble", "DrubbleEnv"),
                  "DrubbleJuggle-v0": ("juggle", "DrubbleJuggleEnv")}


def bare_single_rates(rounds: int, steps: int, reference) -> None:
    """Each single env class (no wrappers) against the reference package's, rounds
    interleaved, printed."""
    def timer(package, env_id: str):
        module_name, class_name = SINGLE_CLASSES[env_id]
        module = importlib.import_module(f"{package.__name__}.envs.{module_name}")
        env = getattr(module, class_name)()
        env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (1000, 4)).astype(np.float32)
        env.step(actions[0])

        def run() -> float:
            start = time.perf_counter()
            for i in range(steps):
                _, _, terminated, truncated, _ = env.step(actions[i % 1000])
                if terminated or truncated:
                    env.reset()
            return time.perf_counter() - start
        return run

    for env_id in SINGLE_CLASSES:
        timers = {"new": timer(drubble_gym, env_id), "reference": timer(reference, env_id)}
        best = dict.fromkeys(timers, math.inf)
        for _ in range(rounds):
            for name, run in timers.items():
                best[name] = min(best[name], run())
        print(f"{env_id + ' single env, no wrappers':<40}: "
              f"{best['reference'] / best['new']:5.2f}x the reference's steps/s "
              f"({steps / best['new']:,.0f} against {steps / best['reference']:,.0f})")


class EnvAndIntegrator:
    """A native vector env and its bare integrator, timed on the same states.

    The env is stepped ``steps`` times with random actions from a steady state
    (after ``warm`` steps, so that episodes of every age and the autoresets they
    bring are in the mix); each step's states (and balls) and applied inputs are
    recorded. A round then times the env's ``steps`` steps from a copy of that
    steady state (so it repeats exactly the recorded run) and the bare
    integrator's ``steps`` calls on the recorded states and inputs: the same
    arithmetic on the same states, with nothing else.
    ``package`` is the drubble_gym package to take the env from (another copy
    of it, imported under another name, serves as the reference).
    """

    def __init__(self, env_id: str, num_envs: int, steps: int, package=drubble_gym,
                 warm: int = 50) -> None:
        module_name, class_name = VECTOR_CLASSES[env_id]
        module = importlib.import_module(f"{package.__name__}.envs.{module_name}")
        self.env_id, self.num_envs, self.steps = env_id, num_envs, steps
        envs = getattr(module, class_name)(num_envs=num_envs)
        envs.reset(seed=0)
        rng = np.random.default_rng(0)
        self.actions = rng.uniform(-1, 1, (warm + steps, num_envs, 4)).astype(np.float32)
        for k in range(warm):
            envs.step(self.actions[k])
        self.actions = self.actions[warm:]
        self.steady = copy.deepcopy(envs)
        batch = envs._batch
        self.task = envs.task
        self.p = batch.p.copy()
        self.states = np.empty((steps, num_envs, 8))
        self.Q = np.empty((steps, num_envs, 4))
        self.balls = np.empty((steps, num_envs, 4)) if env_id != "Drubble-v0" else None
        for k in range(steps):
            self.states[k] = batch.records["player"]
            if self.balls is not None:
                self.balls[k] = batch.records["ball"]
            envs.step(self.actions[k])
            self.Q[k] = batch.out["Q"]
        envs.close()

    def env_seconds(self) -> float:
        envs = copy.deepcopy(self.steady)
        start = time.perf_counter()
        for k in range(self.steps):
            envs.step(self.actions[k])
        elapsed = time.perf_counter() - start
        envs.close()
        return elapsed

    def integrator_seconds(self) -> float:
        states, Q, p, task = self.states.copy(), self.Q, self.p, self.task
        if self.balls is None:
            start = time.perf_counter()
            for k in range(self.steps):
                dy.rk4_batch_kernel(states[k], Q[k], p, task.step_time, task.substeps)
            return time.perf_counter() - start
        balls = self.balls.copy()
        start = time.perf_counter()
        for k in range(self.steps):
            _juggle_integrator(states[k], balls[k], Q[k], p, task.step_time, task.substeps,
                               task.seat_half_width, 1.0 / task.ball_mass, task.restitution)
        return time.perf_counter() - start

    def rates(self, rounds: int, reference: EnvAndIntegrator | None = None) -> dict[str, float]:
        """Best env-steps per second of the env, its integrator (and the reference env),
        their rounds interleaved; and ``"paired"``, the median over the rounds of the
        env's rate over the integrator's in the same round (next to each other in time,
        so that a change in the machine's load shifts both)."""
        timers = {"env": self.env_seconds, "integrator": self.integrator_seconds}
        if reference is not None:
            timers["reference env"] = reference.env_seconds
        timers["integrator"]()  # compile outside the timing
        seconds: dict[str, list[float]] = {name: [] for name in timers}
        for _ in range(rounds):
            for name, timer in timers.items():
                seconds[name].append(timer())
        rates = {name: self.num_envs * self.steps / min(times) for name, times in seconds.items()}
        rates["paired"] = float(np.median(np.array(seconds["integrator"])
                                          / np.array(seconds["env"])))
        return rates


def import_reference(directory: str):
    """Another copy of the package (``directory/drubble_gym``), imported as
    ``drubble_gym_reference`` (its modules import each other relatively)."""
    location = Path(directory) / "drubble_gym" / "__init__.py"
    spec = importlib.util.spec_from_file_location(
        "drubble_gym_reference", location, submodule_search_locations=[str(location.parent)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["drubble_gym_reference"] = module
    spec.loader.exec_module(module)
    return module


def vector_against_integrator(rounds: int, steps: int, reference_dir: str | None) -> None:
    """Each native vector env at N = 1024 against its bare integrator on the same states
    (and against the reference package's env, when given), printed."""
    reference = import_reference(reference_dir) if reference_dir else None
    print(f"{'at N = 1024, ' + str(steps) + ' steps a round':<34}{'env':>12}{'integrator':>12}"
          f"{'env/integ.':>12}{'paired':>8}"
          + (f"{'reference':>12}{'new/ref':>9}" if reference else ""))
    for env_id in VECTOR_CLASSES:
        pair = EnvAndIntegrator(env_id, 1024, steps)
        ref = EnvAndIntegrator(env_id, 1024, steps, reference) if reference else None
        rates = pair.rates(rounds, ref)
        line = (f"{env_id + ' (M env-steps/s)':<34}{rates['env'] / 1e6:12.2f}"
                f"{rates['integrator'] / 1e6:12.2f}{rates['env'] / rates['integrator']:12.1%}"
                f"{rates['paired']:8.1%}")
        if ref is not None:
            line += (f"{rates['reference env'] / 1e6:12.2f}"
                     f"{rates['env'] / rates['reference env']:9.2f}")
        print(line + "  (target >= 80 %)")
    print("(env/integ.: best rates of the rounds; paired: median of the rounds' own ratios)")
    if reference is not None:
        bare_single_rates(rounds, 20_000, reference)


def randomized_against_fixed(rounds: int, steps: int, num_envs: int = 1024) -> None:
    """Each native vector env with every disturbance keyword a range (:data:`RANDOMIZED`)
    against the same keywords fixed at mid-range (:data:`MID_RANGE`), both built once and
    stepped on with the same random actions (autoresets included), rounds interleaved;
    prints the best rates and the randomized step's time over the fixed one's (best rounds,
    and the median of the rounds' own ratios)."""
    actions = np.random.default_rng(0).uniform(-1, 1, (16, num_envs, 4)).astype(np.float32)
    print(f"{'at N = ' + str(num_envs) + ', ' + str(steps) + ' steps a round':<34}"
          f"{'fixed':>12}{'randomized':>12}{'time ratio':>12}{'paired':>8}")
    for env_id in VECTOR_CLASSES:
        envs = {name: gym.make_vec(env_id, num_envs=num_envs, **kwargs)
                for name, kwargs in (("fixed", MID_RANGE), ("randomized", RANDOMIZED))}
        seconds: dict[str, list[float]] = {name: [] for name in envs}
        for env in envs.values():
            env.reset(seed=0)
            env.step(actions[0])  # compile / warm up outside the timing
        for _ in range(rounds):
            for name, env in envs.items():
                start = time.perf_counter()
                for i in range(steps):
                    env.step(actions[i % 16])
                seconds[name].append(time.perf_counter() - start)
        best = {name: min(times) for name, times in seconds.items()}
        paired = float(np.median(np.array(seconds["randomized"]) / np.array(seconds["fixed"])))
        print(f"{env_id + ' (M env-steps/s)':<34}"
              f"{num_envs * steps / best['fixed'] / 1e6:12.2f}"
              f"{num_envs * steps / best['randomized'] / 1e6:12.2f}"
              f"{best['randomized'] / best['fixed']:11.2f}x{paired:7.2f}x  (target <= 1.3)")
        for env in envs.values():
            env.close()
    print("(time ratio: randomized step over fixed step, best rounds; paired: median of the "
          "rounds' own ratios)")


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=30_000)
    parser.add_argument("--vector-steps", type=int, default=500,
                        help="steps of a round of a vector env against its integrator (500, "
                             "Drubble-v0's episode: a round holds one wave of truncations)")
    parser.add_argument("--only-integrator", action="store_true",
                        help="only the vector envs against their integrators")
    parser.add_argument("--only-randomized", action="store_true",
                        help="only the vector envs with every disturbance a range against "
                             "the same disturbances fixed at mid-range")
    parser.add_argument("--reference", metavar="DIR",
                        help="a directory holding another copy of the package (DIR/drubble_gym,"
                             " e.g. from `git archive`), whose vector envs are timed alongside")
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    if args.only_integrator:
        vector_against_integrator(args.rounds, args.vector_steps, args.reference)
        return
    if args.only_randomized:
        randomized_against_fixed(args.rounds, args.vector_steps)
        return

    singles = {"Drubble-v0": [], "DrubbleJuggle-v0": [], "Pendulum-v1": [], "Acrobot-v1": [],
               "CartPole-v1": []}
    vectors = {"native N=1024": [], "sync N=64": [], "juggle native N=1024": [],
               "native N=1024 disturbed": [], "juggle native N=1024 disturbed": []}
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
    for name in ("native N=1024", "juggle native N=1024"):
        slowdown = best[name] / best[f"{name} disturbed"]
        print(f"{name + ', noise + pushes':<34}: {slowdown:6.2f}x the clean step's time"
              "  (target <= 1.3)")
    print()
    randomized_against_fixed(args.rounds, args.vector_steps)
    print()
    vector_against_integrator(args.rounds, args.vector_steps, args.reference)


if __name__ == "__main__":
    main()
