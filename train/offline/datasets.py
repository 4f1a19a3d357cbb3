"""Minari datasets from the project's controllers: ``python -m train datasets``.

Each dataset is a set of episodes of one behaviour on fixed starts ``reset(seed=s)``,
``s = first_seed .. first_seed + episodes - 1`` (by default 1000..1099, so that the
benchmark starts 0..99 stay unseen by anything trained on the data). Ids follow
Minari's ``namespace/env/name-vN`` convention:

| dataset id | behaviour |
|---|---|
| ``drubble/Drubble-v0/lqr-v0`` | ``LQRController`` on the nominal plant |
| ``drubble/Drubble-v0/pd-v0`` | the hand-tuned ``PDController`` |
| ``drubble/Drubble-v0/ppo-v0`` | a PPO run (``--policy RUN``, a ``python -m train`` folder) |
| ``drubble/Drubble-v0/mixed-v0`` | LQR or PD with Gaussian action noise (:class:`MixedBehaviour`) |
| ``drubble/DrubbleJuggle-v0/game-ai-v0`` | the game's computer player (``GameAIController``) |
| ``drubble/DrubbleJuggle-v0/ppo-v0`` | a PPO run on ``DrubbleJuggle-v0`` (``--policy RUN``) |

A PPO dataset is built only when a run for its env is given (``--policy`` may be given
once per env; the env is read from the run's ``run.json``). Every dataset records
``ref_min_score`` (the zero action's mean return on the same starts) and
``ref_max_score`` (the best noiseless controller's mean return on them: LQR, PD and,
when given, PPO on ``Drubble-v0``; the computer player and, when given, PPO on
``DrubbleJuggle-v0``), the algorithm name, a description and the env spec, so that
``minari.load_dataset(id).recover_environment()`` makes the env again (after
``import drubble_gym``). Actions are stored as applied (``float32``, in [−1, 1]); the
episode seeds are in Minari's episode metadata, and replaying an episode's actions from
``reset(seed=...)`` reproduces its observations exactly.

The datasets are written to Minari's local root (``$MINARI_DATASETS_PATH``, default
``~/.minari/datasets``; ``--root`` sets it); nothing is committed to the repository.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drubble_gym.controllers import LQRController
from train.profiles.envs import make_env
from train.runs.folder import read_run
from train.runs.layout import MODEL_FILE

__all__ = [
    "DATASETS",
    "DatasetSpec",
    "MixedBehaviour",
    "build",
    "collect",
    "mean_return",
]

NAMESPACE = "drubble"
DEFAULT_FIRST_SEED = 1000
DEFAULT_EPISODES = 100
MIXED_NOISE_STDS = (0.1, 0.3, 0.6)
#: an episode still running after this many steps means the env never ends one (a bug)
STEP_GUARD = 1_000_000


class MixedBehaviour:
    """The behaviour of ``mixed-v0`` for the episode with index ``index`` and seed ``seed``:
    LQR (even index) or PD (odd) plus ``N(0, σ²)`` action noise, σ = ``MIXED_NOISE_STDS[index
    % 3]``, from a generator seeded with ``seed``; the sum is clipped to [−1, 1]."""

    name = "mixed"

    def __init__(self, env: Any, index: int, seed: int) -> None:
        from drubble_gym.controllers import PDController

        u = env.unwrapped
        self.base = LQRController.from_env(env) if index % 2 == 0 else PDController(
            params=u.params, target_x=u.target_x, target_y=u.target_y)
        self.std = MIXED_NOISE_STDS[index % len(MIXED_NOISE_STDS)]
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self) -> None:
        self.base.reset()
        self.rng = np.random.default_rng(self.seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        a = np.asarray(self.base.act(obs), dtype=np.float64)
        return np.clip(a + self.rng.normal(0.0, self.std, size=a.shape), -1.0, 1.0)


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset: its env, name and the behaviour that makes episode ``index`` (seed
    ``seed``): ``behaviour(env, policy_run, index, seed)`` returns a controller."""

    env_id: str
    name: str
    algorithm: str
    description: str
    behaviour: Callable[[Any, Path | None, int, int], Any]
    needs_policy: bool = False

    @property
    def dataset_id(self) -> str:
        return f"{NAMESPACE}/{self.env_id}/{self.name}-v0"


def _lqr(env: Any, run: Path | None, index: int, seed: int) -> Any:
    return LQRController.from_env(env)


def _pd(env: Any, run: Path | None, index: int, seed: int) -> Any:
    from drubble_gym.controllers import PDController

    u = env.unwrapped
    return PDController(params=u.params, target_x=u.target_x, target_y=u.target_y)


def _game_ai(env: Any, run: Path | None, index: int, seed: int) -> Any:
    from drubble_gym.controllers import GameAIController

    return GameAIController.from_env(env)


def _ppo(env: Any, run: Path | None, index: int, seed: int) -> Any:
    from drubble_gym.controllers import PolicyController

    if run is None:
        raise ValueError("a PPO dataset needs a run folder (--policy RUN)")
    return PolicyController.from_run(run)


DATASETS: tuple[DatasetSpec, ...] = (
    DatasetSpec("Drubble-v0", "lqr", "LQR",
                "LQRController (discrete-time LQR about the least-effort operating point of the "
                "nominal plant) on Drubble-v0.", _lqr),
    DatasetSpec("Drubble-v0", "pd", "PD",
                "The hand-tuned PDController on Drubble-v0.", _pd),
    DatasetSpec("Drubble-v0", "ppo", "PPO",
                "A Stable-Baselines3 PPO policy (deterministic) trained by python -m train "
                "on Drubble-v0.", _ppo, needs_policy=True),
    DatasetSpec("Drubble-v0", "mixed", "LQR and PD with Gaussian action noise",
                "Noisy expert actions on Drubble-v0: episode i is LQR (i even) or PD (i odd) "
                "with Gaussian noise of standard deviation "
                f"{' / '.join(map(str, MIXED_NOISE_STDS))} (i mod 3) added to the normalized "
                "action, clipped to [-1, 1].",
                lambda env, run, index, seed: MixedBehaviour(env, index, seed)),
    DatasetSpec("DrubbleJuggle-v0", "game-ai", "GameAIController",
                "The original game's computer player (GameAIController, predictive tilt) on "
                "DrubbleJuggle-v0 (difficulty hard).", _game_ai),
    DatasetSpec("DrubbleJuggle-v0", "ppo", "PPO",
                "A Stable-Baselines3 PPO policy (deterministic) trained by python -m train "
                "--env DrubbleJuggle-v0.", _ppo, needs_policy=True),
)

#: the noiseless controllers whose best mean return is a dataset's ref_max_score
_REFERENCE_BEHAVIOURS: dict[str, tuple[tuple[str, Callable[..., Any], bool], ...]] = {
    "Drubble-v0": (("lqr", _lqr, False), ("pd", _pd, False), ("ppo", _ppo, True)),
    "DrubbleJuggle-v0": (("game-ai", _game_ai, False), ("ppo", _ppo, True)),
}


def _run(env: Any, controller: Any, seed: int) -> float:
    obs, _ = env.reset(seed=int(seed))
    controller.reset()
    total = 0.0
    for _ in range(STEP_GUARD):
        a = np.asarray(controller.act(obs), dtype=np.float32)
        a = np.clip(a, env.action_space.low, env.action_space.high)
        obs, reward, terminated, truncated, _ = env.step(a)
        total += float(reward)
        if terminated or truncated:
            return total
    raise RuntimeError(f"the episode from seed {seed} did not end in {STEP_GUARD} steps")


def mean_return(env: Any, make: Callable[[int, int], Any], seeds: Sequence[int]) -> float:
    """Mean return over ``seeds`` of the controllers ``make(index, seed)``."""
    return float(np.mean([_run(env, make(i, s), s) for i, s in enumerate(seeds)]))


def collect(env: Any, make: Callable[[int, int], Any], seeds: Sequence[int]) -> tuple[Any, list]:
    """Run one episode per seed through an ``EpisodeRecorder``; return it and the returns."""
    from drubble_gym.play.recording import EpisodeRecorder

    recorder = EpisodeRecorder(env)
    returns = [_run(recorder, make(i, s), s) for i, s in enumerate(seeds)]
    return recorder, returns


def reference_scores(env_id: str, seeds: Sequence[int], policy_runs: dict[str, Path],
                     cache: dict[tuple[str, str], float] | None = None) -> tuple[float, float]:
    """``(ref_min_score, ref_max_score)`` on ``seeds``: the zero action, and the best of the
    env's noiseless controllers (``cache`` keeps measured returns between datasets)."""
    from drubble_gym.controllers import ZeroController

    cache = {} if cache is None else cache
    env = make_env(env_id)
    run = policy_runs.get(env_id)

    def measured(name: str, make: Callable[[int, int], Any]) -> float:
        if (env_id, name) not in cache:
            cache[(env_id, name)] = mean_return(env, make, seeds)
        return cache[(env_id, name)]

    low = measured("zero", lambda i, s: ZeroController())
    best = max(measured(name, lambda i, s, f=f: f(env, run, i, s))
               for name, f, needs_run in _REFERENCE_BEHAVIOURS[env_id]
               if run is not None or not needs_run)
    env.close()
    return low, best


def build(spec: DatasetSpec, seeds: Sequence[int], policy_run: Path | None = None,
          policy_runs: dict[str, Path] | None = None, overwrite: bool = False,
          cache: dict[tuple[str, str], float] | None = None) -> dict[str, Any]:
    """Build one dataset into Minari's local root; return a summary of it."""
    import minari

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must not be empty")
    if spec.needs_policy and policy_run is None:
        raise ValueError(f"{spec.dataset_id} needs a PPO run (--policy RUN)")
    if spec.dataset_id in minari.list_local_datasets():
        if not overwrite:
            raise FileExistsError(f"{spec.dataset_id} already exists (use --overwrite)")
        minari.delete_dataset(spec.dataset_id)
    runs = dict(policy_runs or {})
    if policy_run is not None:
        runs[spec.env_id] = policy_run
    ref_min, ref_max = reference_scores(spec.env_id, seeds, runs, cache)
    env = make_env(spec.env_id)
    started = time.perf_counter()
    recorder, returns = collect(env, lambda i, s: spec.behaviour(env, policy_run, i, s), seeds)
    from drubble_gym import __version__

    algorithm = spec.algorithm if policy_run is None else f"{spec.algorithm} ({policy_run})"
    recorder.save(
        spec.dataset_id,
        algorithm_name=algorithm,
        author="drubble-gym",
        author_email="n/a",
        code_permalink=f"drubble-gym {__version__}: python -m train datasets",
        ref_min_score=ref_min,
        ref_max_score=ref_max,
        description=(f"{spec.description} One episode per start reset(seed=s), "
                     f"s = {seeds[0]}..{seeds[-1]}" if seeds == list(range(seeds[0],
                                                                           seeds[-1] + 1))
                     else f"{spec.description} Starts reset(seed=s) for s in {seeds}."),
        requirements=[f"drubble-gym=={__version__}"],
    )
    env.close()
    return {"dataset_id": spec.dataset_id, "episodes": len(seeds),
            "mean_return": float(np.mean(returns)), "std_return": float(np.std(returns)),
            "ref_min_score": ref_min, "ref_max_score": ref_max,
            "seconds": time.perf_counter() - started}


def _policy_runs(paths: Sequence[str]) -> dict[str, Path]:
    runs: dict[str, Path] = {}
    for p in paths:
        run = Path(p)
        if not (run / MODEL_FILE).is_file():
            raise SystemExit(f"error: {run} is not a training run (no model.zip)")
        env_id = read_run(run).get("env_id")
        if env_id not in _REFERENCE_BEHAVIOURS:
            raise SystemExit(f"error: {run}: run.json names no known env (env_id={env_id!r})")
        if env_id in runs:
            raise SystemExit(f"error: two --policy runs for {env_id}")
        runs[env_id] = run
    return runs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m train datasets", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    names = sorted({f"{s.env_id}/{s.name}" for s in DATASETS})
    parser.add_argument("--only", nargs="+", metavar="ENV/NAME", choices=names, default=None,
                        help=f"build only these ({', '.join(names)}); default: all that can be")
    parser.add_argument("--policy", action="append", default=[], metavar="RUN",
                        help="a python -m train run folder; its env's PPO dataset is built")
    parser.add_argument("--episodes", type=int, default=DEFAULT_EPISODES,
                        help=f"episodes per dataset (default {DEFAULT_EPISODES})")
    parser.add_argument("--first-seed", type=int, default=DEFAULT_FIRST_SEED,
                        help=f"seed of the first episode (default {DEFAULT_FIRST_SEED})")
    parser.add_argument("--root", default=None,
                        help="Minari data root (sets MINARI_DATASETS_PATH)")
    parser.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    return parser


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1 or args.first_seed < 0:
        raise SystemExit("error: --episodes must be >= 1 and --first-seed >= 0")
    if args.root is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(Path(args.root).resolve())
    runs = _policy_runs(args.policy)
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    cache: dict[tuple[str, str], float] = {}
    for spec in DATASETS:
        key = f"{spec.env_id}/{spec.name}"
        if args.only is not None and key not in args.only:
            continue
        run = runs.get(spec.env_id) if spec.needs_policy else None
        if spec.needs_policy and run is None:
            print(f"skip {spec.dataset_id}: no --policy run for {spec.env_id}", flush=True)
            continue
        try:
            s = build(spec, seeds, run, runs, overwrite=args.overwrite, cache=cache)
        except FileExistsError as e:
            print(f"skip {e}", flush=True)
            continue
        print(f"{s['dataset_id']}: {s['episodes']} episodes, return {s['mean_return']:.2f} "
              f"± {s['std_return']:.2f} (ref min {s['ref_min_score']:.2f}, ref max "
              f"{s['ref_max_score']:.2f}), {s['seconds']:.0f} s", flush=True)
    return 0
