"""Stable-Baselines3 training on a Drubble env: ``python -m train [--env ID] [...]``.

``--algo ppo|a2c|sac|td3`` (default ppo) picks the algorithm and its default
hyperparameter file ``train/hyperparams/<algo>.yml``. ``--residual lqr`` trains
a residual policy (``train/residual.py``): the env receives LQR's action plus
the policy's, in training, in the evaluations and wherever the run's policy is
loaded later (``train/policy.py``). A config entry with ``vec_env: native``
trains on the env's own vector env (``train/vec_env.py``), all envs stepped in
one compiled kernel; its numba threads are set by ``--numba-threads``
(default 1, the fastest on a busy machine) and torch's by ``--threads``.

Run folder (``--out``, default ``runs/<env id>``)::

    run.json                 env id, algo, seed, hyperparameters, progress, status
    model.zip                final model
    vecnormalize.pkl         its VecNormalize statistics (when the config normalizes)
    best_model.zip           best on the evaluation seeds (+ best_vecnormalize.pkl)
    checkpoints/             <algo>_<n>_steps.zip + <algo>_vecnormalize_<n>_steps.pkl
    monitor/seg<k>/*.monitor.csv   training episodes (one segment per (re)start)
    eval/evaluations.npz     EvalCallback results on the fixed evaluation seeds, and
                             wall_s: the run's wall-clock seconds at each evaluation
    tb/                      TensorBoard logs (when tensorboard is installed)
    learning_curve.png       episode return against timesteps and wall-clock, the
                             baseline's line and the evaluation that first reached it
    policy.gif               the trained policy on one evaluation start
    final_eval.json          the final model and the baseline on the benchmark seeds,
                             and the time to the baseline (below)

The run's wall-clock counts from the moment ``python -m train`` has parsed its
arguments (before torch is imported and the envs are built), summed over
resumed segments. The time to the baseline
(``time_to_baseline_s`` in ``final_eval.json``; the baseline is LQR on
``Drubble-v0``) is the wall-clock at the end of the first evaluation whose mean
return on the fixed evaluation seeds is at least the baseline's mean on the
same seeds; ``timesteps_to_baseline`` is the timestep count then. Both are null
when no evaluation reached it (or the task has no baseline).

Checkpoints, the final model and its statistics are written atomically (a
temporary file renamed into place, the statistics before the model), so a
checkpoint whose model file exists is complete. ``--resume OUT`` continues
from the newest valid checkpoint and names each one it skips (a damaged zip, a
model without its statistics).

While a run uses its folder, the folder is locked (``.train.lock``, see
``train/runlock.py``): a second ``--resume`` of it, or an ``--overwrite`` of
it, is refused. Ctrl-C and SIGTERM save a checkpoint, set the status to
``interrupted`` and exit with 130 (Ctrl-C) or 143 (SIGTERM). A run whose
configuration is rejected at start-up (a hyperparameter of the wrong kind, an
unknown PPO argument, env keywords the env refuses) stops with one line and
writes nothing.

What the run is compared with comes from the env id's task profile
(``train/tasks.py``): LQR on ``Drubble-v0``, the game's computer player on
``DrubbleJuggle-v0``, nothing on other Gymnasium ids (they train and evaluate
on the return alone).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import signal
import sys
import threading
import time
import zipfile
from functools import partial
from pathlib import Path

import numpy as np

from train.profiles.envs import BENCHMARK_SEEDS, FixedSeedsWrapper, make_env
from train.profiles.episodes import mean_return
from train.profiles.registry import check_env_id, profile_for
from train.runs.folder import (
    atomic_write,
    folder_entries,
    read_run,
    remove_artefacts,
    undo_new_run,
    write_run,
)
from train.runs.layout import LEADERBOARD_DIR, RUN_FILE
from train.runs.lock import RunInUseError, RunLock
from train.sb3.config import (
    ALGOS,
    OFF_POLICY,
    action_noise,
    algo_kwargs,
    check_config,
    default_config,
    load_hyperparams,
    log_std_cap,
    normalize_kwargs,
    parse_overrides,
)

#: checkpoint file prefix of a run whose run.json names no algorithm (runs before --algo)
CKPT_PREFIX = "ppo"
#: files and folders a run writes (the only things --overwrite removes)
RUN_ARTEFACTS = [
    RUN_FILE,
    "model.zip",
    "vecnormalize.pkl",
    "best_model.zip",
    "best_vecnormalize.pkl",
    "checkpoints",
    "monitor",
    "eval",
    "tb",
    "learning_curve.png",
    "policy.gif",
    "final_eval.json",
]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m train",
        description="Train a Stable-Baselines3 algorithm on a Drubble env (CPU).",
    )
    p.add_argument("--algo", choices=ALGOS, default=None,
                   help="ppo (default), a2c, sac or td3; config default "
                        "train/hyperparams/<algo>.yml")
    p.add_argument("--residual", choices=["lqr"], default=None,
                   help="lqr: train a residual policy whose action is added to LQR's "
                        "(Drubble-v0 only; see train/residual.py)")
    p.add_argument("--zero-action-head", action="store_true",
                   help="zero the policy's last layer at the start, so that a --residual "
                        "policy starts as LQR itself")
    p.add_argument("--backend", choices=["sb3", "rllib"], default="sb3",
                   help="sb3 (default) or rllib: Ray RLlib PPO, see "
                        "python -m train --backend rllib --help")
    p.add_argument("--self-play", action="store_true",
                   help="train against a pool of the policy's own snapshots (DrubbleVolley-v0, "
                        "or DrubbleDouble-v0 with --env; python -m train.selfplay train "
                        "--help)")
    p.add_argument("--env", default="Drubble-v0",
                   help="env id (default: Drubble-v0; any Gymnasium id trains, without a "
                        "baseline unless train/tasks.py has a profile for it)")
    p.add_argument("--timesteps", type=int, default=None,
                   help="total timesteps (config: n_timesteps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (config: n_envs)")
    p.add_argument("--out", default=None, help="output folder (default: runs/<env id>)")
    p.add_argument("--config", default=None,
                   help="hyperparameter file (default: train/hyperparams/<algo>.yml)")
    p.add_argument(
        "--hyperparams",
        nargs="+",
        metavar="KEY=VALUE",
        default=None,
        help="override config entries, values parsed as YAML, e.g. n_steps=128",
    )
    p.add_argument("--subproc", action="store_true",
                   help="use SubprocVecEnv instead of DummyVecEnv")
    p.add_argument("--resume", metavar="OUT", default=None, help="continue the run in OUT")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard logs")
    p.add_argument("--video-steps", type=int, default=500, help="steps in policy.gif (0: none)")
    p.add_argument(
        "--final-eval-seeds",
        type=int,
        default=BENCHMARK_SEEDS,
        help="benchmark seeds 0..N-1 for the final evaluation (0: skip)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    p.add_argument("--numba-threads", type=int, default=1,
                   help="numba threads of the native vector env's kernel (default: 1; "
                        "0: numba's own default)")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity")
    return p


# --------------------------------------------------------------------------- helpers


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C would raise ``KeyboardInterrupt``."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


def one_line(exc: BaseException) -> str:
    """An exception's message on one line."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _out_path(value: str, flag: str) -> Path:
    if not value.strip():
        raise SystemExit(f"error: {flag} must name a folder, not an empty string")
    return Path(value)


# --------------------------------------------------------------------------- checkpoints


def run_algo(run: dict) -> str:
    """The algorithm of a run (``run.json``'s ``algo``; ppo for runs that predate it)."""
    algo = run.get("algo", CKPT_PREFIX)
    if algo not in ALGOS:
        raise ValueError(f"run.json names an unknown algorithm {algo!r}")
    return algo


def algo_class(algo: str):
    """The Stable-Baselines3 class of ``algo`` (``ppo`` -> ``stable_baselines3.PPO``)."""
    import stable_baselines3

    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; use one of {', '.join(ALGOS)}")
    return getattr(stable_baselines3, algo.upper())


def checkpoints(run_dir: Path, prefix: str | None = None) -> list[tuple[int, Path, Path | None]]:
    """``(timesteps, model_path, vecnormalize_path or None)`` sorted by timesteps.

    Lists every checkpoint model file, valid or not (see ``checkpoint_problem``).
    ``prefix`` is the algorithm's name (default: the run's, from ``run.json``).
    """
    out = []
    folder = Path(run_dir) / "checkpoints"
    if not folder.is_dir():
        return out
    if prefix is None:
        try:
            prefix = run_algo(read_run(Path(run_dir)))
        except (FileNotFoundError, ValueError):
            prefix = CKPT_PREFIX
    for path in folder.glob(f"{prefix}_*_steps.zip"):
        m = re.fullmatch(rf"{prefix}_(\d+)_steps\.zip", path.name)
        if not m:
            continue
        n = int(m.group(1))
        vn = folder / f"{prefix}_vecnormalize_{n}_steps.pkl"
        out.append((n, path, vn if vn.is_file() else None))
    return sorted(out)


def checkpoint_problem(model_path: Path, stats_path: Path | None, needs_stats: bool) -> str | None:
    """Why a checkpoint cannot be resumed from, or None when it looks complete.

    Checks that the model is an intact SB3 zip (every member's CRC) and, for a
    run that normalizes, that its statistics exist and unpickle.
    """
    from drubble_gym.controllers.policy import load_vecnormalize_stats

    try:
        with zipfile.ZipFile(model_path) as z:
            damaged = z.testzip()
            names = set(z.namelist())
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        return f"corrupt checkpoint (not a readable zip: {one_line(exc)})"
    if damaged is not None:
        return f"corrupt checkpoint (damaged member {damaged})"
    if not {"data", "policy.pth"} <= names:
        return "corrupt checkpoint (not a Stable-Baselines3 model)"
    if needs_stats:
        if stats_path is None:
            return "model without its normalization statistics"
        try:
            load_vecnormalize_stats(stats_path)
        except (FileNotFoundError, ValueError) as exc:
            return one_line(exc)
    return None


def save_checkpoint(model, out: Path, prefix: str = CKPT_PREFIX) -> Path:
    """Save model and statistics atomically as ``checkpoints/<prefix>_<n>_steps.zip``
    (+ ``<prefix>_vecnormalize_<n>_steps.pkl``), the statistics first."""
    folder = out / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    n = model.num_timesteps
    return save_model(model, folder / f"{prefix}_{n}_steps.zip",
                      folder / f"{prefix}_vecnormalize_{n}_steps.pkl")


def save_model(model, model_path: Path, stats_path: Path) -> Path:
    """Write the statistics (when the model has them), then the model, each atomically."""
    vn = model.get_vec_normalize_env()
    if vn is not None:
        atomic_write(stats_path, lambda tmp: vn.save(str(tmp)))

    def write_model(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            model.save(f)

    return atomic_write(model_path, write_model)


# --------------------------------------------------------------------------- run folder


def prepare_out(out: Path, overwrite: bool) -> tuple[RunLock, bool]:
    """Create and lock ``out``, or refuse when it holds another run (unless
    ``overwrite``) or when a live process holds it. Returns the held lock and
    whether the folder was created here."""
    if out.exists() and not out.is_dir():
        raise SystemExit(f"error: output path {out} exists and is not a folder")
    created = not out.exists()
    if out.is_dir() and folder_entries(out):
        is_run = (out / RUN_FILE).exists() or (out / "model.zip").exists()
        if not overwrite:
            what = "holds another run" if is_run else "is not empty"
            raise SystemExit(
                f"error: output folder {out} {what}; pass --overwrite to replace it, "
                f"--resume {out} to continue it, or choose another --out"
            )
        if not is_run:
            raise SystemExit(
                f"error: output folder {out} is not empty and is not a training run; "
                "refusing to overwrite it"
            )
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out)
    try:
        lock.acquire()
    except RunInUseError as exc:
        raise SystemExit(f"error: {exc}") from None
    if overwrite:
        remove_artefacts(out, RUN_ARTEFACTS)
    return lock, created


# --------------------------------------------------------------------------- envs


def build_train_env(env_id, cfg, n_envs, seed, monitor_dir, subproc, residual=None):
    """The training ``VecEnv`` of a config: ``vec_env`` dummy (``DummyVecEnv``),
    subproc (``SubprocVecEnv``, also with ``subproc=True``) or native (the env's
    own vector env through ``train.vec_env``); with ``residual="lqr"`` wrapped
    so that LQR's action is added to the policy's (put VecNormalize on top)."""
    venv = _build_vec_env(env_id, cfg, n_envs, seed, monitor_dir, subproc)
    if residual == "lqr":
        from train.sb3.residual import make_residual

        venv = make_residual(venv)
    return venv


def _build_vec_env(env_id, cfg, n_envs, seed, monitor_dir, subproc):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kind = str(cfg.get("vec_env", "dummy")).lower()
    if kind == "native" and not subproc:
        from train.sb3.vec_env import make_native_vec_env

        return make_native_vec_env(env_id, n_envs=n_envs, seed=seed,
                                   env_kwargs=dict(cfg.get("env_kwargs") or {}),
                                   monitor_dir=None if monitor_dir is None else str(monitor_dir))
    use_subproc = subproc or kind == "subproc"
    return make_vec_env(
        partial(make_env, env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=dict(cfg.get("env_kwargs") or {}),
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        vec_env_cls=SubprocVecEnv if use_subproc and n_envs > 1 else DummyVecEnv,
    )


def build_eval_env(env_id, cfg, residual=None):
    """The evaluation env on the fixed evaluation seeds (``eval_seeds``), residual
    like the training env when ``residual="lqr"``.

    For ``vec_env: native`` it is the native vector env with one env per
    evaluation episode (``eval_env.seed(eval_seed_start)`` before each
    evaluation starts env ``i`` from seed ``eval_seed_start + i``), otherwise a
    ``DummyVecEnv`` of one env that cycles through the seeds (``restart`` rewinds
    it): the same starts either way, the first stepped in one kernel.
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    seeds = eval_seeds(cfg)
    if str(cfg.get("vec_env", "dummy")).lower() == "native":
        from train.sb3.vec_env import make_native_vec_env

        venv = make_native_vec_env(env_id, n_envs=len(seeds), seed=seeds[0],
                                   env_kwargs=dict(cfg.get("env_kwargs") or {}))
        if residual == "lqr":
            from train.sb3.residual import make_residual

            venv = make_residual(venv)
        return venv

    def _make():
        env = make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
        if residual == "lqr":
            from train.sb3.residual import ResidualLQRWrapper

            env = ResidualLQRWrapper(env)
        return Monitor(FixedSeedsWrapper(env, seeds))

    return DummyVecEnv([_make])


def build_benchmark_env(env_id, cfg, residual=None):
    """A native vector env of one env per benchmark seed ``0 ..
    benchmark_eval_episodes - 1`` (``benchmark_env.seed(0)`` before each
    evaluation), or None when the config asks for none or does not train on the
    native vector env."""
    n = int(cfg.get("benchmark_eval_episodes", 0))
    if n <= 0 or str(cfg.get("vec_env", "dummy")).lower() != "native":
        return None
    from train.sb3.vec_env import make_native_vec_env

    venv = make_native_vec_env(env_id, n_envs=n, seed=0,
                               env_kwargs=dict(cfg.get("env_kwargs") or {}))
    if residual == "lqr":
        from train.sb3.residual import make_residual

        venv = make_residual(venv)
    return venv


def eval_seeds(cfg) -> list[int]:
    start = int(cfg.get("eval_seed_start", 1000))
    return list(range(start, start + int(cfg.get("n_eval_episodes", 10))))


def model_kwargs(cfg: dict, algo: str, n_actions: int) -> dict:
    """The constructor arguments of ``algo`` for a config, with ``action_noise``
    from ``noise_type``/``noise_std`` for SAC and TD3 (``ValueError`` when a
    config gives action noise to PPO or A2C)."""
    kwargs = algo_kwargs(cfg)
    if cfg.get("log_std_cap") is not None and (
            algo in OFF_POLICY or kwargs.get("use_sde", False)):
        raise ValueError(f"log_std_cap caps the Gaussian policy's log_std of PPO and A2C "
                         f"without use_sde; {algo}"
                         f"{' with use_sde' if algo not in OFF_POLICY else ''} has none")
    noise = action_noise(cfg, n_actions)
    if noise is not None:
        if algo not in OFF_POLICY:
            raise ValueError(f"noise_type is action noise for {' and '.join(OFF_POLICY)}; "
                             f"{algo} explores with its own policy noise")
        kwargs["action_noise"] = noise
    return kwargs


def policy_for(cfg: dict, algo: str, env, kwargs: dict):
    """The policy argument of ``algo`` for a config: the config's policy name, or for
    ``policy: MirrorSymmetricPolicy`` (PPO and A2C) the class, with the env's mirror
    added to ``kwargs["policy_kwargs"]`` (``ValueError`` for an env without one)."""
    from train.sb3.symmetry import POLICY_NAME, MirrorSymmetricPolicy, mirror_policy_kwargs

    name = cfg.get("policy", "MlpPolicy")
    if name != POLICY_NAME:
        return name
    if algo in OFF_POLICY:
        raise ValueError(f"{POLICY_NAME} is an actor-critic policy for PPO and A2C, not {algo}")
    kwargs["policy_kwargs"] = {**(kwargs.get("policy_kwargs") or {}),
                               **mirror_policy_kwargs(env)}
    return MirrorSymmetricPolicy


def check_start(env_id: str, cfg: dict, algo: str = "ppo", residual: str | None = None) -> None:
    """Refuse, with one line, a configuration that would fail at start-up.

    Checks the config's entries, makes the env with its ``env_kwargs`` (and
    the residual wrapper) and builds the algorithm with its arguments on a
    throw-away vector env of the config's kind; nothing is written.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    env_kwargs = dict(cfg.get("env_kwargs") or {})
    try:
        check_config(cfg)
        normalize_kwargs(cfg)
    except ValueError as exc:
        raise SystemExit(f"error: bad hyperparameters: {one_line(exc)}") from None
    try:
        env = make_env(env_id, **env_kwargs)
    except Exception as exc:  # noqa: BLE001 - any refusal by the env is the user's input
        raise SystemExit(f"error: {env_id} refuses env_kwargs {env_kwargs}: "
                         f"{one_line(exc)}") from None
    try:
        kwargs = model_kwargs(cfg, algo, int(np.prod(env.action_space.shape or (1,))))
        policy = policy_for(cfg, algo, env, kwargs)
        if residual == "lqr":
            from train.sb3.residual import lqr_for

            lqr_for(env)
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"error: bad hyperparameters: {one_line(exc)}") from None
    finally:
        env.close()
    n_envs = int(cfg["n_envs"])
    if str(cfg.get("vec_env", "dummy")).lower() == "native":
        venv = _build_vec_env(env_id, cfg, n_envs, None, None, False)
    else:
        venv = DummyVecEnv([partial(make_env, env_id, **env_kwargs)] * n_envs)
    try:
        algo_class(algo)(policy, venv, device="cpu", verbose=0, **kwargs)
    except Exception as exc:  # noqa: BLE001 - the algorithm's refusal of the user's arguments
        m = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
        why = f"unknown {algo.upper()} argument {m.group(1)!r}" if m else one_line(exc)
        raise SystemExit(f"error: bad hyperparameters: {why}") from None
    finally:
        venv.close()


# --------------------------------------------------------------------------- callbacks


def make_callbacks(out: Path, cfg: dict, n_envs: int, eval_env, prefix: str = CKPT_PREFIX,
                   clock=None, benchmark_env=None, timer: PhaseTimer | None = None):
    """Checkpoints every ``checkpoint_freq`` and evaluations every ``eval_freq``
    timesteps; ``clock()`` gives the run's wall-clock seconds, recorded with each
    evaluation as ``wall_s`` in ``eval/evaluations.npz``.

    With ``benchmark_env`` (a native vector env of one env per benchmark seed,
    see ``build_benchmark_env``), every evaluation also runs the policy from the
    benchmark seeds, recorded as ``benchmark_results``: for the record only (the
    time to the baseline on those seeds), never for choosing the best model.
    With ``timer``, the time spent in rollouts, evaluations and updates is added
    up in it."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import sync_envs_normalization

    native_eval = str(cfg.get("vec_env", "dummy")).lower() == "native"

    class SaveBestStats(BaseCallback):
        """On a new best evaluation: save the matching VecNormalize statistics."""

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                atomic_write(out / "best_vecnormalize.pkl", lambda t: vn.save(str(t)))
            return True

    class FixedSeedEval(EvalCallback):
        """EvalCallback whose every evaluation starts from the same seeds, and that
        records the run's wall-clock at the end of each evaluation."""

        def _on_step(self) -> bool:
            evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if not evaluating:
                return super()._on_step()
            started = time.perf_counter()
            if native_eval:
                self.eval_env.seed(eval_seeds(cfg)[0])
            else:
                self.eval_env.env_method("restart")
            keep_going = super()._on_step()
            if self.benchmark_env is not None and len(self.evaluations_timesteps) > len(
                    self.benchmark_results):
                sync_envs_normalization(self.training_env, self.benchmark_env)
                self.benchmark_results.append(list(first_episode_returns(
                    self.model, self.benchmark_env)))
            if timer is not None:
                timer.evaluation += time.perf_counter() - started
            if len(self.evaluations_timesteps) > len(self.wall_s):
                now = float(clock()) if clock is not None else float("nan")
                self.wall_s = self.wall_s + [now] * (len(self.evaluations_timesteps)
                                                     - len(self.wall_s))
                if self.log_path is not None:
                    extra = {}
                    if self.evaluations_successes:
                        extra["successes"] = self.evaluations_successes
                    if self.benchmark_results:
                        extra["benchmark_results"] = np.asarray(self.benchmark_results)
                    np.savez(self.log_path, timesteps=self.evaluations_timesteps,
                             results=self.evaluations_results,
                             ep_lengths=self.evaluations_length,
                             wall_s=np.asarray(self.wall_s, dtype=float), **extra)
            return keep_going

    class AtomicCheckpoint(BaseCallback):
        """Every ``save_freq`` calls: ``save_checkpoint`` (model and statistics)."""

        def __init__(self, save_freq: int) -> None:
            super().__init__()
            self.save_freq = save_freq

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                save_checkpoint(self.model, out, prefix)
            return True

    class LogStdCap(BaseCallback):
        """Before each rollout: clamp the policy's log standard deviation to the
        ``log_std_cap`` schedule at the run's progress (the rollout and the
        update that follows start from the capped noise)."""

        def __init__(self, cap) -> None:
            super().__init__()
            self.cap = cap

        def _on_rollout_start(self) -> None:
            import torch

            progress = 1.0 - self.model.num_timesteps / max(self.model._total_timesteps, 1)
            with torch.no_grad():
                self.model.policy.log_std.clamp_(max=self.cap(max(progress, 0.0)))

        def _on_step(self) -> bool:
            return True

    class PhaseTiming(BaseCallback):
        """Adds the wall-clock of each rollout (evaluations excluded) and of each
        update (everything between two rollouts) to ``timer``."""

        def _on_rollout_start(self) -> None:
            now = time.perf_counter()
            if timer.mark is not None:
                timer.update += now - timer.mark
            timer.mark = now
            timer.evaluation_at_mark = timer.evaluation

        def _on_rollout_end(self) -> None:
            now = time.perf_counter()
            timer.rollout += (now - timer.mark) - (timer.evaluation - timer.evaluation_at_mark)
            timer.mark = now

        def _on_step(self) -> bool:
            return True

    ckpt = AtomicCheckpoint(max(int(cfg["checkpoint_freq"]) // n_envs, 1))
    evalcb = FixedSeedEval(
        eval_env,
        n_eval_episodes=int(cfg["n_eval_episodes"]),
        eval_freq=max(int(cfg["eval_freq"]) // n_envs, 1),
        log_path=str(out / "eval"),
        best_model_save_path=str(out),
        deterministic=True,
        callback_on_new_best=SaveBestStats(),
        verbose=0,
    )
    evalcb.wall_s = []
    evalcb.benchmark_results = []
    evalcb.benchmark_env = benchmark_env
    # keep earlier evaluations of a resumed run in evaluations.npz
    npz = out / "eval" / "evaluations.npz"
    if npz.is_file():
        data = np.load(npz)
        evalcb.evaluations_timesteps = list(data["timesteps"])
        evalcb.evaluations_results = [list(r) for r in data["results"]]
        evalcb.evaluations_length = [list(r) for r in data["ep_lengths"]]
        n = len(data["timesteps"])
        wall = list(data["wall_s"]) if "wall_s" in data.files else []
        evalcb.wall_s = [float(w) for w in wall[:n]] + [float("nan")] * (n - len(wall[:n]))
        if "benchmark_results" in data.files and len(data["benchmark_results"]) == n:
            evalcb.benchmark_results = [list(r) for r in data["benchmark_results"]]
        elif benchmark_env is not None and n:
            evalcb.benchmark_env = None  # earlier evaluations lack them: keep the file consistent
        if len(data["results"]):
            evalcb.best_mean_reward = float(np.max(np.mean(data["results"], axis=1)))
    callbacks = [ckpt, evalcb]
    from train.sb3.symmetry import POLICY_NAME, MirrorSync

    if cfg.get("policy") == POLICY_NAME:
        callbacks.insert(0, MirrorSync())  # before the checkpoint and the evaluation
    cap = log_std_cap(cfg)
    if cap is not None:
        callbacks.append(LogStdCap(cap))
    if timer is not None:
        callbacks.append(PhaseTiming())
    return CallbackList(callbacks)


def first_episode_returns(model, venv) -> np.ndarray:
    """The deterministic policy's return in the first episode of each env of
    ``venv`` after ``venv.seed(0)`` (env ``i`` from seed ``i``), in env order:
    column ``i`` of ``benchmark_results`` is seed ``i``."""
    venv.seed(0)
    obs = venv.reset()
    returns = np.zeros(venv.num_envs)
    running = np.ones(venv.num_envs, dtype=bool)
    while running.any():
        actions, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, _ = venv.step(actions)
        returns[running] += rewards[running]
        running &= ~dones
    return returns


class PhaseTimer:
    """Wall-clock seconds of a training segment spent collecting rollouts, in the
    periodic evaluations, and in the updates between rollouts (gradient steps,
    checkpoints, logging)."""

    def __init__(self) -> None:
        self.rollout = self.evaluation = self.update = 0.0
        self.mark: float | None = None
        self.evaluation_at_mark = 0.0

    def finish(self) -> None:
        """Close the last update (the one after the last rollout)."""
        if self.mark is not None:
            self.update += time.perf_counter() - self.mark
            self.mark = None

    def as_dict(self) -> dict:
        return {"rollout_s": round(self.rollout, 3), "evaluation_s": round(self.evaluation, 3),
                "update_s": round(self.update, 3)}


def _close(venv) -> None:
    """Close the envs; subprocess envs may already be gone after Ctrl-C."""
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone
        pass


# --------------------------------------------------------------------------- main


def _setup_new(args) -> tuple[Path, dict, RunLock, bool]:
    env_id = check_env_id(args.env)
    out = _out_path(args.out, "--out") if args.out is not None else Path("runs") / env_id
    algo = args.algo or "ppo"
    if args.zero_action_head and args.residual is None:
        print("note: --zero-action-head without --residual: the untrained policy acts 0")
    try:
        config = args.config if args.config is not None else default_config(algo)
        cfg, found = load_hyperparams(env_id, config)
        cfg.update(parse_overrides(args.hyperparams))
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {one_line(exc)}") from None
    if not found:
        print(f"note: no entry for {env_id} in the hyperparameter file; using defaults")
    if args.timesteps is not None:
        cfg["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        cfg["n_envs"] = args.n_envs
    check_start(env_id, cfg, algo, args.residual)
    lock, created = prepare_out(out, args.overwrite)
    run = {
        "env_id": env_id,
        "algo": algo,
        "residual": args.residual,
        "zero_action_head": bool(args.zero_action_head),
        "seed": args.seed,
        "hyperparams": cfg,
        "total_timesteps": int(cfg["n_timesteps"]),
        "timesteps_done": 0,
        "segments": 0,
        "wall_time_s": 0.0,
        "elapsed_s": 0.0,
        "status": "created",
        "command": " ".join(sys.argv),
    }
    write_run(out, run)
    return out, run, lock, created


def _setup_resume(args) -> tuple[Path, dict, RunLock]:
    out = _out_path(args.resume, "--resume")
    try:
        run = read_run(out)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: cannot resume: {exc}") from None
    check_env_id(run["env_id"])
    try:
        algo = run_algo(run)
    except ValueError as exc:
        raise SystemExit(f"error: cannot resume {out}: {exc}") from None
    for flag, given, recorded in (("--algo", args.algo, algo),
                                  ("--residual", args.residual, run.get("residual"))):
        if given is not None and given != recorded:
            raise SystemExit(f"error: cannot resume {out} with {flag} {given}: the run was "
                             f"trained with {flag} {recorded}")
    lock = RunLock(out)
    try:
        lock.acquire()
    except RunInUseError as exc:
        raise SystemExit(f"error: cannot resume: {exc}") from None
    if args.timesteps is not None:
        run["total_timesteps"] = int(args.timesteps)
        run["hyperparams"]["n_timesteps"] = int(args.timesteps)
    return out, run, lock


def newest_valid_checkpoint(out: Path, needs_stats: bool, tb: str | None):
    """``(checkpoint, model)`` of the newest checkpoint that loads, printing each
    newer one skipped and why; SystemExit when none does."""
    algo = run_algo(read_run(out))
    found = checkpoints(out, algo)
    if not found:
        raise SystemExit(f"error: cannot resume {out}: no checkpoint in {out / 'checkpoints'}")
    skipped = []
    for ckpt in reversed(found):
        problem = checkpoint_problem(ckpt[1], ckpt[2], needs_stats)
        if problem is None:
            try:
                model = algo_class(algo).load(str(ckpt[1]), device="cpu", tensorboard_log=tb)
            except Exception as exc:  # noqa: BLE001 - an unloadable file is a skipped checkpoint
                problem = f"corrupt checkpoint ({one_line(exc)})"
        if problem is None:
            return ckpt, model
        skipped.append(f"{ckpt[1].name}: {problem}")
        print(f"skipping checkpoint {ckpt[1].name}: {problem}")
    raise SystemExit(f"error: cannot resume {out}: no valid checkpoint "
                     f"(skipped {'; '.join(skipped)})")


def train(args) -> int:
    """Run ``python -m train`` with parsed ``args``; SIGTERM acts as Ctrl-C meanwhile."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if main_thread else None
    try:
        return _train(args)
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def set_threads(torch_threads: int, numba_threads: int) -> None:
    """Set torch's intra-op threads and numba's (the native vector env's kernel;
    0 leaves numba's default, more than it has is capped)."""
    import numba
    import torch

    torch.set_num_threads(max(1, int(torch_threads)))
    if numba_threads > 0:
        numba.set_num_threads(min(int(numba_threads), numba.config.NUMBA_NUM_THREADS))


def _train(args) -> int:
    started = time.time()
    set_threads(args.threads, args.numba_threads)
    resuming = args.resume is not None
    if resuming:
        out, run, lock = _setup_resume(args)
        created = False
    else:
        out, run, lock, created = _setup_new(args)
    try:
        return _run(args, out, run, resuming, created, lock, started)
    finally:
        lock.release()


def baseline_on_eval_seeds(env_id: str, cfg: dict, seeds: list[int] | None = None
                           ) -> float | None:
    """The task baseline's mean return on the fixed evaluation seeds, or on ``seeds``
    (None without a baseline)."""
    profile = profile_for(env_id)
    if profile.baseline is None:
        return None
    env = make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
    try:
        return mean_return(env, profile.make_baseline(env),
                                  eval_seeds(cfg) if seeds is None else seeds)[0]
    finally:
        env.close()


def _run(args, out: Path, run: dict, resuming: bool, created: bool, lock: RunLock,
         started: float) -> int:
    """Build the envs and the model (or load the checkpoint), train, save, finish."""
    from stable_baselines3.common.vec_env import VecNormalize

    env_id, cfg, seed = run["env_id"], run["hyperparams"], int(run["seed"])
    algo, residual = run_algo(run), run.get("residual")
    n_envs = int(cfg["n_envs"])
    total = int(run["total_timesteps"])
    segment = int(run.get("segments", 0))
    norm = normalize_kwargs(cfg)
    elapsed_before = float(run.get("elapsed_s", 0.0))

    def clock() -> float:
        return elapsed_before + time.time() - started

    tb = None
    if not args.no_tensorboard and importlib.util.find_spec("tensorboard") is not None:
        tb = str(out / "tb")
    progress = not args.no_progress
    if progress and any(importlib.util.find_spec(m) is None for m in ("tqdm", "rich")):
        progress = False

    ckpt = model = None
    if resuming:
        ckpt, model = newest_valid_checkpoint(out, norm is not None, tb)
        if ckpt[0] >= total:
            print(f"{out}: already trained for {ckpt[0]} >= {total} timesteps; "
                  "pass --timesteps to train for longer")
            _finish(out, run, args)
            return 0

    venv = None
    try:
        # different env seeds for each segment so a resumed run does not replay starts
        venv = build_train_env(
            env_id, cfg, n_envs, seed + 10_000 * segment, out / "monitor" / f"seg{segment}",
            args.subproc, residual,
        )
        eval_env = build_eval_env(env_id, cfg, residual)
        benchmark_env = build_benchmark_env(env_id, cfg, residual)
        if norm is not None:
            if ckpt is not None:
                venv = VecNormalize.load(str(ckpt[2]), venv)
                venv.training = True
            else:
                venv = VecNormalize(venv, **norm)
            eval_env = VecNormalize(eval_env, training=False,
                                    norm_obs=norm.get("norm_obs", True),
                                    norm_reward=False, gamma=norm.get("gamma", 0.99))
            if benchmark_env is not None:
                benchmark_env = VecNormalize(benchmark_env, training=False,
                                             norm_obs=norm.get("norm_obs", True),
                                             norm_reward=False, gamma=norm.get("gamma", 0.99))
        if model is not None:
            model.set_env(venv)
            print(f"resuming {out} from {ckpt[1].name} "
                  f"({model.num_timesteps} of {total} timesteps)")
        else:
            kwargs = model_kwargs(cfg, algo, int(np.prod(venv.action_space.shape)))
            probe = make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
            try:
                policy = policy_for(cfg, algo, probe, kwargs)
            finally:
                probe.close()
            model = algo_class(algo)(
                policy, venv, seed=seed, device="cpu",
                tensorboard_log=tb, verbose=args.verbose, **kwargs,
            )
            if run.get("zero_action_head"):
                from train.sb3.residual import zero_action_head

                zero_action_head(model)
        if tb is None:
            # SB3's own default logger makes an empty /tmp/SB3-<date> folder per run
            from stable_baselines3.common.logger import HumanOutputFormat, Logger

            model.set_logger(Logger(None, [HumanOutputFormat(sys.stdout)] if args.verbose
                                    else []))
        timer = PhaseTimer()
        callbacks = make_callbacks(out, cfg, n_envs, eval_env, algo, clock,
                                   benchmark_env=benchmark_env, timer=timer)
    except BaseException:
        if venv is not None:
            _close(venv)
        if not resuming:
            undo_new_run(out, lock, created, RUN_ARTEFACTS)
        raise

    run.update(status="running", segments=segment + 1)
    write_run(out, run)
    remaining = total - model.num_timesteps
    t0 = time.time()
    interrupted: KeyboardInterrupt | None = None
    try:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=progress,
            reset_num_timesteps=not resuming,
            tb_log_name=algo.upper(),
        )
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated)
        interrupted = exc
    wall = time.time() - t0
    timer.finish()
    run["wall_time_s"] = float(run.get("wall_time_s", 0.0)) + wall
    earlier = run.get("profile") or {}
    run["profile"] = {k: round(float(earlier.get(k, 0.0)) + v, 3)
                      for k, v in timer.as_dict().items()}
    run["elapsed_s"] = clock()
    run["timesteps_done"] = int(model.num_timesteps)
    path = save_checkpoint(model, out, algo)
    if interrupted is not None:
        run["status"] = "interrupted"
        write_run(out, run)
        _close(venv)
        what = "terminated (SIGTERM)" if isinstance(interrupted, Terminated) else "interrupted"
        print(f"\n{what} at {model.num_timesteps} timesteps; checkpoint saved to {path}\n"
              f"continue with: python -m train --resume {out}")
        return 143 if isinstance(interrupted, Terminated) else 130

    save_model(model, out / "model.zip", out / "vecnormalize.pkl")
    run["status"] = "done"
    run["elapsed_s"] = clock()
    write_run(out, run)
    _close(venv)
    print(f"trained {model.num_timesteps} timesteps in {wall:.0f} s ({out / 'model.zip'})")
    _finish(out, run, args)
    return 0


def time_to_baseline(out: Path, baseline: float | None, results: str = "results",
                     suffix: str = "") -> dict:
    """``time_to_baseline_s`` and ``timesteps_to_baseline`` of a run (see the module
    docstring), from ``eval/evaluations.npz``; None for both when not reached.

    ``results="benchmark_results"`` reads the evaluations on the benchmark seeds
    instead (``baseline`` then being the baseline's mean on those seeds); the keys
    then end in ``suffix``."""
    none = {f"time_to_baseline{suffix}_s": None, f"timesteps_to_baseline{suffix}": None}
    npz = Path(out) / "eval" / "evaluations.npz"
    if baseline is None or not npz.is_file():
        return none
    data = np.load(npz)
    if "wall_s" not in data.files or results not in data.files or not len(data["timesteps"]):
        return none
    from train.evaluation.plots import first_reached

    i = first_reached(np.mean(data[results], axis=1), baseline, data["wall_s"])
    if i is None:
        return none
    return {f"time_to_baseline{suffix}_s": round(float(data["wall_s"][i]), 1),
            f"timesteps_to_baseline{suffix}": int(data["timesteps"][i])}


#: the trajectory-optimization ceiling of Drubble-v0 (python -m train.ceiling)
CEILING_FOLDER = LEADERBOARD_DIR


def ceiling_for(env_id: str, cfg: dict) -> dict | None:
    """The ceiling of ``leaderboard/ceiling.csv`` (``train.leaderboard.load_ceiling``)
    for the nominal ``Drubble-v0``, None for other envs or when the file is absent."""
    if env_id != "Drubble-v0" or cfg.get("env_kwargs"):
        return None
    from train.leaderboard.page import load_ceiling

    try:
        return load_ceiling(CEILING_FOLDER)
    except ValueError as exc:
        print(f"warning: no ceiling line in the learning curve: {one_line(exc)}")
        return None


def _finish(out: Path, run: dict, args) -> None:
    """Artefacts after training: the task's baseline on the evaluation seeds,
    learning curve, GIF, final evaluation against the baseline."""
    import gymnasium as gym

    from train.evaluation import plots
    from train.evaluation.evaluate import evaluate_run, summary_lines

    env_id = run["env_id"]
    cfg = run["hyperparams"]
    profile = profile_for(env_id)
    baseline = baseline_on_eval_seeds(env_id, cfg)
    run["baseline"] = profile.baseline
    run["baseline_eval_seeds_return"] = baseline
    reached = time_to_baseline(out, baseline)
    n_benchmark = int(cfg.get("benchmark_eval_episodes", 0))
    benchmark_baseline = None
    if n_benchmark > 0 and baseline is not None:
        benchmark_baseline = baseline_on_eval_seeds(env_id, cfg, list(range(n_benchmark)))
        reached.update(time_to_baseline(out, benchmark_baseline, "benchmark_results",
                                        "_on_benchmark_seeds"))
        reached["baseline_benchmark_seeds_return"] = benchmark_baseline
    run.update(reached)
    title = f"{run_algo(run).upper()}{' + LQR residual' if run.get('residual') else ''} {env_id}"
    plots.learning_curve(out, out / "learning_curve.png", baseline=baseline,
                         baseline_label=profile.baseline_label or "", title=title,
                         benchmark_baseline=benchmark_baseline,
                         ceiling=ceiling_for(env_id, cfg))
    if args.video_steps > 0:
        try:
            from train.evaluation import video

            video.record_gif(out, out / "policy.gif", steps=args.video_steps,
                             seed=eval_seeds(cfg)[0])
        except (ImportError, gym.error.DependencyNotInstalled) as exc:
            print(f"warning: could not write policy.gif: {one_line(exc)}")
    if args.final_eval_seeds > 0 and (out / "model.zip").is_file():
        result = evaluate_run(out, seeds=range(args.final_eval_seeds), compare_baseline=True)
        result.update(reached, baseline_eval_seeds_return=baseline,
                      elapsed_s=run.get("elapsed_s"), timesteps=run.get("timesteps_done"),
                      profile=run.get("profile"))
        run["final_eval"] = result
        text = json.dumps(result, indent=2)
        atomic_write(out / "final_eval.json", lambda tmp: tmp.write_text(text))
        for line in summary_lines(result):
            print(f"final model, {line}")
    if baseline is not None:
        when = ("not reached" if reached["time_to_baseline_s"] is None else
                f"{reached['time_to_baseline_s']:.0f} s ({reached['timesteps_to_baseline']} "
                "timesteps)")
        print(f"time to {profile.baseline} on the evaluation seeds ({baseline:.1f}): {when}")
    if benchmark_baseline is not None:
        t = reached["time_to_baseline_on_benchmark_seeds_s"]
        when = ("not reached" if t is None else
                f"{t:.0f} s ({reached['timesteps_to_baseline_on_benchmark_seeds']} timesteps)")
        print(f"time to {profile.baseline} on the benchmark seeds 0..{n_benchmark - 1} "
              f"({benchmark_baseline:.1f}): {when}")
    if run.get("profile"):
        print("wall-clock of training: " + ", ".join(
            f"{k[:-2]} {v:.0f} s" for k, v in run["profile"].items()))
    write_run(out, run)


def run(args: argparse.Namespace) -> int:
    try:
        return train(args)
    except KeyboardInterrupt as exc:  # outside model.learn: what was saved is kept
        print("\ninterrupted outside training; the saved model and checkpoints, if any, are "
              "kept (python -m train --resume OUT redoes the plots, GIF and final evaluation)")
        return 143 if isinstance(exc, Terminated) else 130
