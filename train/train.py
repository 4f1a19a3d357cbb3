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

Ctrl-C saves a checkpoint (model + statistics) and exits with status 130;
``python -m train --resume OUT`` continues from the newest checkpoint.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import shutil
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

from . import common
from .config import DEFAULT_CONFIG, load_hyperparams, normalize_kwargs, parse_overrides, ppo_kwargs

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
    p.add_argument("--env", default="Drubble-v0", help="env id (default: Drubble-v0)")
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


# --------------------------------------------------------------------------- run folder


def checkpoints(run_dir: Path) -> list[tuple[int, Path, Path | None]]:
    """``(timesteps, model_path, vecnormalize_path or None)`` sorted by timesteps."""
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


def prepare_out(out: Path, overwrite: bool) -> None:
    """Create ``out`` or refuse when it holds another run (unless ``overwrite``)."""
    if out.exists() and not out.is_dir():
        raise SystemExit(f"error: output path {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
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
        for name in RUN_ARTEFACTS:
            path = out / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
    out.mkdir(parents=True, exist_ok=True)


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


# --------------------------------------------------------------------------- callbacks


def make_callbacks(out: Path, cfg: dict, n_envs: int, eval_env, vecnormalized: bool):
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )

    class SaveBestStats(BaseCallback):
        """On a new best evaluation: save the matching VecNormalize statistics."""

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                vn.save(str(out / "best_vecnormalize.pkl"))
            return True

    class FixedSeedEval(EvalCallback):
        """EvalCallback whose every evaluation starts from the same seeds."""

        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.env_method("restart")
            return super()._on_step()

    ckpt = CheckpointCallback(
        save_freq=max(int(cfg["checkpoint_freq"]) // n_envs, 1),
        save_path=str(out / "checkpoints"),
        name_prefix=CKPT_PREFIX,
        save_vecnormalize=vecnormalized,
    )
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
    except Exception:  # noqa: BLE001 - nothing left to save in the envs
        pass


def save_checkpoint(model, out: Path) -> Path:
    folder = out / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    n = model.num_timesteps
    path = folder / f"{CKPT_PREFIX}_{n}_steps.zip"
    model.save(str(path))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(folder / f"{CKPT_PREFIX}_vecnormalize_{n}_steps.pkl"))
    return path


# --------------------------------------------------------------------------- main


def _setup_new(args):
    env_id = common.check_env_id(args.env)
    cfg, found = load_hyperparams(env_id, args.config)
    if not found:
        print(f"note: no entry for {env_id} in the hyperparameter file; using defaults")
    try:
        cfg.update(parse_overrides(args.hyperparams))
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from exc
    if args.timesteps is not None:
        cfg["n_timesteps"] = args.timesteps
    if args.n_envs is not None:
        cfg["n_envs"] = args.n_envs
    if int(cfg["n_envs"]) < 1 or int(cfg["n_timesteps"]) < 1:
        raise SystemExit("error: --n-envs and --timesteps must be positive")
    out = Path(args.out) if args.out else Path("runs") / env_id
    prepare_out(out, args.overwrite)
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
    return out, run


def _setup_resume(args):
    out = Path(args.resume)
    try:
        run = common.read_run(out)
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(f"error: cannot resume: {exc}") from exc
    common.check_env_id(run["env_id"])
    if args.timesteps is not None:
        run["total_timesteps"] = int(args.timesteps)
        run["hyperparams"]["n_timesteps"] = int(args.timesteps)
    return out, run


def train(args) -> int:
    import torch

    torch.set_num_threads(max(1, args.threads))
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    resuming = args.resume is not None
    out, run = _setup_resume(args) if resuming else _setup_new(args)
    env_id, cfg, seed = run["env_id"], run["hyperparams"], int(run["seed"])
    n_envs = int(cfg["n_envs"])
    total = int(run["total_timesteps"])
    segment = int(run.get("segments", 0))

    ckpt = None
    if resuming:
        found = checkpoints(out)
        if not found:
            raise SystemExit(f"error: cannot resume {out}: no checkpoint in {out / 'checkpoints'}")
        ckpt = found[-1]
        if ckpt[0] >= total:
            print(f"{out}: already trained for {ckpt[0]} >= {total} timesteps; "
                  "pass --timesteps to train for longer")
            _finish(out, run, None, args)
            return 0

    # different env seeds for each segment so a resumed run does not replay starts
    venv = build_train_env(
        env_id, cfg, n_envs, seed + 10_000 * segment, out / "monitor" / f"seg{segment}",
        args.subproc,
    )
    norm = normalize_kwargs(cfg)
    eval_env = build_eval_env(env_id, cfg)
    if norm is not None:
        if ckpt is not None and ckpt[2] is not None:
            venv = VecNormalize.load(str(ckpt[2]), venv)
            venv.training = True
        else:
            venv = VecNormalize(venv, **norm)
        eval_env = VecNormalize(eval_env, training=False, norm_obs=norm.get("norm_obs", True),
                                norm_reward=False, gamma=norm.get("gamma", 0.99))

    tb = None
    if not args.no_tensorboard and importlib.util.find_spec("tensorboard") is not None:
        tb = str(out / "tb")
    progress = not args.no_progress
    if progress and any(importlib.util.find_spec(m) is None for m in ("tqdm", "rich")):
        progress = False

    if ckpt is not None:
        try:
            model = PPO.load(str(ckpt[1]), env=venv, device="cpu", tensorboard_log=tb)
        except Exception as exc:
            raise SystemExit(f"error: corrupt checkpoint {ckpt[1]}: {exc}") from exc
        print(f"resuming {out} from {ckpt[1].name} ({model.num_timesteps} of {total} timesteps)")
    else:
        model = PPO(
            cfg.get("policy", "MlpPolicy"), venv, seed=seed, device="cpu",
            tensorboard_log=tb, verbose=args.verbose, **ppo_kwargs(cfg),
        )

    callbacks = make_callbacks(out, cfg, n_envs, eval_env, norm is not None)
    run.update(status="running", segments=segment + 1)
    common.write_run(out, run)
    remaining = total - model.num_timesteps
    t0 = time.time()
    interrupted = False
    try:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=progress,
            reset_num_timesteps=not resuming,
            tb_log_name="PPO",
        )
    except KeyboardInterrupt:
        interrupted = True
    wall = time.time() - t0
    run["wall_time_s"] = float(run.get("wall_time_s", 0.0)) + wall
    run["timesteps_done"] = int(model.num_timesteps)
    path = save_checkpoint(model, out)
    if interrupted:
        run["status"] = "interrupted"
        common.write_run(out, run)
        _close(venv)
        print(f"\ninterrupted at {model.num_timesteps} timesteps; checkpoint saved to {path}\n"
              f"continue with: python -m train --resume {out}")
        return 130

    model.save(str(out / "model.zip"))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(out / "vecnormalize.pkl"))
    run["status"] = "done"
    common.write_run(out, run)
    _close(venv)
    print(f"trained {model.num_timesteps} timesteps in {wall:.0f} s ({out / 'model.zip'})")
    _finish(out, run, model, args)
    return 0


def _finish(out: Path, run: dict, model, args) -> None:
    """Artefacts after training: LQR baseline, learning curve, GIF, final evaluation."""
    from . import plots
    from .evaluate import evaluate_run

    env_id = run["env_id"]
    cfg = run["hyperparams"]
    lqr = None
    if common.is_drubble(env_id):
        env = common.make_env(env_id, **dict(cfg.get("env_kwargs") or {}))
        try:
            lqr_ctrl = common.lqr_for_env(env)
            lqr, _, _ = common.mean_return(env, lqr_ctrl, eval_seeds(cfg))
        except Exception as exc:  # report, but keep the run's other artefacts
            print(f"warning: LQR baseline unavailable: {exc}")
        env.close()
    run["lqr_eval_seeds_return"] = lqr
    plots.learning_curve(out, out / "learning_curve.png", baseline=lqr, title=env_id)
    if args.video_steps > 0:
        try:
            from . import video

            video.record_gif(out, out / "policy.gif", steps=args.video_steps,
                             seed=eval_seeds(cfg)[0])
        except Exception as exc:
            print(f"warning: could not write policy.gif: {exc}")
    if args.final_eval_seeds > 0 and (out / "model.zip").is_file():
        result = evaluate_run(out, seeds=range(args.final_eval_seeds), compare_lqr=True)
        run["final_eval"] = result
        (out / "final_eval.json").write_text(json.dumps(result, indent=2))
        line = (f"final model on seeds 0..{args.final_eval_seeds - 1}: "
                f"{result['mean']:.1f} ± {result['std']:.1f}")
        if result.get("lqr_mean") is not None:
            line += f"   (LQR {result['lqr_mean']:.1f} ± {result['lqr_std']:.1f})"
        print(line)
    common.write_run(out, run)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return train(args)
    except KeyboardInterrupt:  # during the final artefacts: the model is saved already
        print("\ninterrupted after training; the saved model and checkpoints are kept "
              "(python -m train --resume OUT redoes the plots, GIF and final evaluation)")
        return 130
