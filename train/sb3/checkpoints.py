"""Checkpoints and saved models of an SB3 run: names, atomic saves, the newest one that loads."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

from drubble_gym.controllers.run_files import DEFAULT_ALGORITHM, algorithm_class
from drubble_gym.controllers.run_files import run_algorithm as run_algo
from train.runs.folder import atomic_write, one_line, read_run
from train.sb3.config import ALGOS

#: checkpoint file prefix of a run whose run.json names no algorithm (runs before --algo)
CKPT_PREFIX = DEFAULT_ALGORITHM

__all__ = ["CKPT_PREFIX", "algo_class", "checkpoint_problem", "checkpoints",
           "newest_valid_checkpoint", "run_algo", "save_checkpoint", "save_model"]


def algo_class(algo: str):
    """The class of ``algo`` in the registry (``ppo`` -> ``stable_baselines3.PPO``,
    ``ppo_lstm`` -> ``sb3_contrib.RecurrentPPO``); ``ValueError`` for another name."""
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; use one of {', '.join(ALGOS)}")
    return algorithm_class(algo)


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
