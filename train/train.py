"""PPO training on a Drubble env: ``python -m train [--env ID] [...]``.

Run folder (``--out``, default ``runs/<env id>``)::

    run.json                 env id, seed, hyperparameters, progress, status
    model.zip                final model
    vecnormalize.pkl         its VecNormalize statistics (when the config normalizes)
    best_model.zip           best on the evaluation seeds (+ best_vecnormalize.pkl)
    checkpoints/             ppo_<n>_steps.zip + ppo_vecnormalize_<n>_steps.pkl
    monitor/seg<k>/<i>.monitor.csv   training episodes (one segment per (re)start)
    eval/evaluations.npz     EvalCallback results on the fixed evaluation seeds
    tb/                      TensorBoard logs (when tensorboard is installed)
    learning_curve.png       episode return against timesteps, LQR baseline line
    policy.gif               the trained policy on one evaluation start
    final_eval.json          the final model and LQR on the benchmark seeds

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
import shutil
import signal
import sys
import threading
import time
import zipfile
from functools import partial
from pathlib import Path

import numpy as np

from . import common
from .config import (
    DEFAULT_CONFIG,
    check_config,
    load_hyperparams,
    normalize_kwargs,
    parse_overrides,
    ppo_kwargs,
)
from .runlock import LOCK_NAME, RunInUseError, RunLock
from .tasks import profile_for

CKPT_PREFIX = "ppo"
#: files and folders a run writes (the only things --overwrite removes)
RUN_ARTEFACTS = [
    common.RUN_FILE,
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
        description="Train Stable-Baselines3 PPO on a Drubble env (CPU).",
    )
    p.add_argument("--backend", choices=["sb3", "rllib"], default="sb3",
                   help="sb3 (default) or rllib: Ray RLlib PPO, see "
                        "python -m train --backend rllib --help")
    p.add_argument("--self-play", action="store_true",
                   help="train against a pool of the policy's own snapshots (DrubbleVolley-v0; "
                        "python -m train.selfplay train --help)")
    p.add_argument("--env", default="Drubble-v0",
                   help="env id (default: Drubble-v0; any Gymnasium id trains, without a "
                        "baseline unless train/tasks.py has a profile for it)")
    p.add_argument("--timesteps", type=int, default=None,
                   help="total timesteps (config: n_timesteps)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (config: n_envs)")
    p.add_argument("--out", default=None, help="output folder (default: runs/<env id>)")
    p.add_argument("--config", default=None,
                   help=f"hyperparameter file (default: {DEFAULT_CONFIG})")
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
        default=common.BENCHMARK_SEEDS,
        help="benchmark seeds 0..N-1 for the final evaluation (0: skip)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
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


def checkpoints(run_dir: Path) -> list[tuple[int, Path, Path | None]]:
    """``(timesteps, model_path, vecnormalize_path or None)`` sorted by timesteps.

    Lists every checkpoint model file, valid or not (see ``checkpoint_problem``).
    """
    out = []
    folder = Path(run_dir) / "checkpoints"
    if not folder.is_dir():
        return out
    for path in folder.glob(f"{CKPT_PREFIX}_*_steps.zip"):
        m = re.fullmatch(rf"{CKPT_PREFIX}_(\d+)_steps\.zip", path.name)
        if not m:
            continue
        n = int(m.group(1))
        vn = folder / f"{CKPT_PREFIX}_vecnormalize_{n}_steps.pkl"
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


def save_checkpoint(model, out: Path) -> Path:
    """Save model and statistics atomically as ``checkpoints/ppo_<n>_steps.zip``
    (+ ``ppo_vecnormalize_<n>_steps.pkl``), the statistics first."""
    folder = out / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    n = model.num_timesteps
    return save_model(model, folder / f"{CKPT_PREFIX}_{n}_steps.zip",
                      folder / f"{CKPT_PREFIX}_vecnormalize_{n}_steps.pkl")


def save_model(model, model_path: Path, stats_path: Path) -> Path:
    """Write the statistics (when the model has them), then the model, each atomically."""
    vn = model.get_vec_normalize_env()
    if vn is not None:
        common.atomic_write(stats_path, lambda tmp: vn.save(str(tmp)))

    def write_model(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            model.save(f)

    return common.atomic_write(model_path, write_model)


# --------------------------------------------------------------------------- run folder


def _folder_entries(out: Path) -> list[Path]:
    return [p for p in out.iterdir() if p.name != LOCK_NAME]


def _remove_artefacts(out: Path) -> None:
    for name in RUN_ARTEFACTS:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def prepare_out(out: Path, overwrite: bool) -> tuple[RunLock, bool]:
    """Create and lock ``out``, or refuse when it holds another run (unless
    ``overwrite``) or when a live process holds it. Returns the held lock and
    whether the folder was created here."""
    if out.exists() and not out.is_dir():
        raise SystemExit(f"error: output path {out} exists and is not a folder")
    created = not out.exists()
    if out.is_dir() and _folder_entries(out):
        is_run = (out / common.RUN_FILE).exists() or (out / "model.zip").exists()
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
        _remove_artefacts(out)
    return lock, created


def _undo_new_run(out: Path, lock: RunLock, created: bool) -> None:
    """Remove what a run that failed at start-up wrote, so a retry is not blocked."""
    _remove_artefacts(out)
    lock.release()
    if created and not any(out.iterdir()):
        out.rmdir()


# --------------------------------------------------------------------------- envs


def build_train_env(env_id, cfg, n_envs, seed, monitor_dir, subproc):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    use_subproc = subproc or str(cfg.get("vec_env", "dummy")).lower() == "subproc"
    return make_vec_env(
        partial(common.make_env, env_id),
        n_envs=n_envs,
        seed=seed,
        env_kwargs=dict(cfg.get("env_kwargs") or {}),
        monitor_dir=str(monitor_dir),
        vec_env_cls=SubprocVecEnv if use_subproc and n_envs > 1 else DummyVecEnv,
    )


def build_eval_env(env_id, cfg):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    seeds = eval_seeds(cfg)

    def _make():
        env = common.make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
        return Monitor(common.FixedSeedsWrapper(env, seeds))

    return DummyVecEnv([_make])


def eval_seeds(cfg) -> list[int]:
    start = int(cfg.get("eval_seed_start", 1000))
    return list(range(start, start + int(cfg.get("n_eval_episodes", 10))))


def check_start(env_id: str, cfg: dict) -> None:
    """Refuse, with one line, a configuration that would fail at start-up.

    Checks the config's entries, makes the env with its ``env_kwargs`` and
    builds PPO with its arguments on a throw-away vector env; nothing is
    written.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    try:
        check_config(cfg)
        normalize_kwargs(cfg)
        kwargs = ppo_kwargs(cfg)
    except ValueError as exc:
        raise SystemExit(f"error: bad hyperparameters: {one_line(exc)}") from None
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    try:
        common.make_env(env_id, **env_kwargs).close()
    except Exception as exc:  # noqa: BLE001 - any refusal by the env is the user's input
        raise SystemExit(f"error: {env_id} refuses env_kwargs {env_kwargs}: "
                         f"{one_line(exc)}") from None
    venv = DummyVecEnv([partial(common.make_env, env_id, **env_kwargs)] * int(cfg["n_envs"]))
    try:
        PPO(cfg.get("policy", "MlpPolicy"), venv, device="cpu", verbose=0, **kwargs)
    except Exception as exc:  # noqa: BLE001 - PPO's refusal of the user's arguments
        m = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
        why = f"unknown PPO argument {m.group(1)!r}" if m else one_line(exc)
        raise SystemExit(f"error: bad hyperparameters: {why}") from None
    finally:
        venv.close()


# --------------------------------------------------------------------------- callbacks


def make_callbacks(out: Path, cfg: dict, n_envs: int, eval_env):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback

    class SaveBestStats(BaseCallback):
        """On a new best evaluation: save the matching VecNormalize statistics."""

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                common.atomic_write(out / "best_vecnormalize.pkl", lambda t: vn.save(str(t)))
            return True

    class FixedSeedEval(EvalCallback):
        """EvalCallback whose every evaluation starts from the same seeds."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.env_method("restart")
            return super()._on_step()

    class AtomicCheckpoint(BaseCallback):
        """Every ``save_freq`` calls: ``save_checkpoint`` (model and statistics)."""

        def __init__(self, save_freq: int) -> None:
            super().__init__()
            self.save_freq = save_freq

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                save_checkpoint(self.model, out)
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
    # keep earlier evaluations of a resumed run in evaluations.npz
    npz = out / "eval" / "evaluations.npz"
    if npz.is_file():
        data = np.load(npz)
        evalcb.evaluations_timesteps = list(data["timesteps"])
        evalcb.evaluations_results = [list(r) for r in data["results"]]
        evalcb.evaluations_length = [list(r) for r in data["ep_lengths"]]
        if len(data["results"]):
            evalcb.best_mean_reward = float(np.max(np.mean(data["results"], axis=1)))
    return CallbackList([ckpt, evalcb])


def _close(venv) -> None:
    """Close the envs; subprocess envs may already be gone after Ctrl-C."""
    try:
        venv.close()
    except (EOFError, BrokenPipeError, ConnectionResetError):  # workers already gone
        pass


# --------------------------------------------------------------------------- main


def _setup_new(args) -> tuple[Path, dict, RunLock, bool]:
    env_id = common.check_env_id(args.env)
    out = _out_path(args.out, "--out") if args.out is not None else Path("runs") / env_id
    try:
        cfg, found = load_hyperparams(env_id, args.config)
        cfg.update(parse_overrides(args.hyperparams))
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: {one_line(exc)}") from None
    if not found:
        print(f"note: no entry for {env_id} in the hyperparameter file; using defaults")
    if args.timesteps is not None:
        cfg["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        cfg["n_envs"] = args.n_envs
    check_start(env_id, cfg)
    lock, created = prepare_out(out, args.overwrite)
    run = {
        "env_id": env_id,
        "seed": args.seed,
        "hyperparams": cfg,
        "total_timesteps": int(cfg["n_timesteps"]),
        "timesteps_done": 0,
        "segments": 0,
        "wall_time_s": 0.0,
        "status": "created",
        "command": " ".join(sys.argv),
    }
    common.write_run(out, run)
    return out, run, lock, created


def _setup_resume(args) -> tuple[Path, dict, RunLock]:
    out = _out_path(args.resume, "--resume")
    try:
        run = common.read_run(out)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: cannot resume: {exc}") from None
    common.check_env_id(run["env_id"])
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
    from stable_baselines3 import PPO

    found = checkpoints(out)
    if not found:
        raise SystemExit(f"error: cannot resume {out}: no checkpoint in {out / 'checkpoints'}")
    skipped = []
    for ckpt in reversed(found):
        problem = checkpoint_problem(ckpt[1], ckpt[2], needs_stats)
        if problem is None:
            try:
                model = PPO.load(str(ckpt[1]), device="cpu", tensorboard_log=tb)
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


def _train(args) -> int:
    import torch

    torch.set_num_threads(max(1, args.threads))
    resuming = args.resume is not None
    if resuming:
        out, run, lock = _setup_resume(args)
        created = False
    else:
        out, run, lock, created = _setup_new(args)
    try:
        return _run(args, out, run, resuming, created, lock)
    finally:
        lock.release()


def _run(args, out: Path, run: dict, resuming: bool, created: bool, lock: RunLock) -> int:
    """Build the envs and the model (or load the checkpoint), train, save, finish."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    env_id, cfg, seed = run["env_id"], run["hyperparams"], int(run["seed"])
    n_envs = int(cfg["n_envs"])
    total = int(run["total_timesteps"])
    segment = int(run.get("segments", 0))
    norm = normalize_kwargs(cfg)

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
            args.subproc,
        )
        eval_env = build_eval_env(env_id, cfg)
        if norm is not None:
            if ckpt is not None:
                venv = VecNormalize.load(str(ckpt[2]), venv)
                venv.training = True
            else:
                venv = VecNormalize(venv, **norm)
            eval_env = VecNormalize(eval_env, training=False,
                                    norm_obs=norm.get("norm_obs", True),
                                    norm_reward=False, gamma=norm.get("gamma", 0.99))
        if model is not None:
            model.set_env(venv)
            print(f"resuming {out} from {ckpt[1].name} "
                  f"({model.num_timesteps} of {total} timesteps)")
        else:
            model = PPO(
                cfg.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu",
                tensorboard_log=tb, verbose=args.verbose, **ppo_kwargs(cfg),
            )
        callbacks = make_callbacks(out, cfg, n_envs, eval_env)
    except BaseException:
        if venv is not None:
            _close(venv)
        if not resuming:
            _undo_new_run(out, lock, created)
        raise

    run.update(status="running", segments=segment + 1)
    common.write_run(out, run)
    remaining = total - model.num_timesteps
    t0 = time.time()
    interrupted: KeyboardInterrupt | None = None
    try:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=progress,
            reset_num_timesteps=not resuming,
            tb_log_name="PPO",
        )
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated)
        interrupted = exc
    wall = time.time() - t0
    run["wall_time_s"] = float(run.get("wall_time_s", 0.0)) + wall
    run["timesteps_done"] = int(model.num_timesteps)
    path = save_checkpoint(model, out)
    if interrupted is not None:
        run["status"] = "interrupted"
        common.write_run(out, run)
        _close(venv)
        what = "terminated (SIGTERM)" if isinstance(interrupted, Terminated) else "interrupted"
        print(f"\n{what} at {model.num_timesteps} timesteps; checkpoint saved to {path}\n"
              f"continue with: python -m train --resume {out}")
        return 143 if isinstance(interrupted, Terminated) else 130

    save_model(model, out / "model.zip", out / "vecnormalize.pkl")
    run["status"] = "done"
    common.write_run(out, run)
    _close(venv)
    print(f"trained {model.num_timesteps} timesteps in {wall:.0f} s ({out / 'model.zip'})")
    _finish(out, run, args)
    return 0


def _finish(out: Path, run: dict, args) -> None:
    """Artefacts after training: the task's baseline on the evaluation seeds,
    learning curve, GIF, final evaluation against the baseline."""
    import gymnasium as gym

    from . import plots
    from .evaluate import evaluate_run, summary_lines

    env_id = run["env_id"]
    cfg = run["hyperparams"]
    profile = profile_for(env_id)
    baseline = None
    if profile.baseline is not None:
        env = common.make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
        try:
            baseline, _, _ = common.mean_return(env, profile.make_baseline(env), eval_seeds(cfg))
        finally:
            env.close()
    run["baseline"] = profile.baseline
    run["baseline_eval_seeds_return"] = baseline
    plots.learning_curve(out, out / "learning_curve.png", baseline=baseline,
                         baseline_label=profile.baseline_label or "", title=env_id)
    if args.video_steps > 0:
        try:
            from . import video

            video.record_gif(out, out / "policy.gif", steps=args.video_steps,
                             seed=eval_seeds(cfg)[0])
        except (ImportError, gym.error.DependencyNotInstalled) as exc:
            print(f"warning: could not write policy.gif: {one_line(exc)}")
    if args.final_eval_seeds > 0 and (out / "model.zip").is_file():
        result = evaluate_run(out, seeds=range(args.final_eval_seeds), compare_baseline=True)
        run["final_eval"] = result
        text = json.dumps(result, indent=2)
        common.atomic_write(out / "final_eval.json", lambda tmp: tmp.write_text(text))
        for line in summary_lines(result):
            print(f"final model, {line}")
    common.write_run(out, run)


def main(argv=None) -> int:
    # --backend rllib hands the whole command line to the RLlib trainer (its own flags).
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--backend", choices=["sb3", "rllib"], default="sb3")
    pre.add_argument("--self-play", action="store_true")
    known, rest = pre.parse_known_args(argv)
    if known.backend == "rllib":
        from . import rllib_backend

        return rllib_backend.main(rest)
    if known.self_play:  # PPO against a pool of its own snapshots (DrubbleVolley-v0)
        from . import selfplay

        return selfplay.main(["train", *rest])
    args = build_parser().parse_args(rest)
    try:
        return train(args)
    except KeyboardInterrupt as exc:  # outside model.learn: what was saved is kept
        print("\ninterrupted outside training; the saved model and checkpoints, if any, are "
              "kept (python -m train --resume OUT redoes the plots, GIF and final evaluation)")
        return 143 if isinstance(exc, Terminated) else 130
