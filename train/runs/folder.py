"""The run folder's layout and its safe writes: ``run.json``, atomic replacement of any
file, and the removal of what a run that failed at start-up wrote.

Every module that reads or writes a run folder goes through here (file names in
:mod:`train.runs.layout`).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

from drubble_gym.atomic import atomic_write  # noqa: F401  (the run folder's writer)
from train.runs.layout import ARTEFACTS, BEST_FILE, BEST_MODEL_FILE, RUN_FILE
from train.runs.lock import LOCK_NAME, RunLock


def read_run(run_dir: Path) -> dict:
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a training run (no {RUN_FILE})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt run file {path}: {exc}") from exc


def write_run(run_dir: Path, info: dict) -> None:
    """Write ``run.json`` atomically (a reader sees the old file or the new one)."""
    text = json.dumps(info, indent=2, sort_keys=True, default=str)
    atomic_write(Path(run_dir) / RUN_FILE, lambda tmp: tmp.write_text(text))


#: the packages whose builds decide a run's numbers, recorded in ``run.json``'s ``machine``
RECORDED_PACKAGES = ("numpy", "numba", "torch", "gymnasium", "stable_baselines3", "scipy")


def machine_record() -> dict[str, Any]:
    """Where a run is trained, for ``run.json``: the CPU (its model name, its vector
    instruction sets among :data:`SIMD_FLAGS`, the number the process may use), the
    platform, Python and the installed versions of :data:`RECORDED_PACKAGES` (``None``
    for one not installed); two runs of one commit that differ can then be told apart by
    what they ran on."""
    return {"cpu": _cpu_model(), "simd": _simd_flags(), "cpus": len(os.sched_getaffinity(0))
            if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "platform": platform.platform(), "python": platform.python_version(),
            "packages": {name: _version(name) for name in RECORDED_PACKAGES}}


#: the CPU features that change which kernels numpy, numba and torch run
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")


def _cpuinfo(key: str) -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(key):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def _cpu_model() -> str:
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def _simd_flags() -> list[str] | None:
    flags = _cpuinfo("flags")
    return None if flags is None else [f for f in SIMD_FLAGS if f in flags.split()]


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def folder_entries(folder: Path) -> list[Path]:
    """What ``folder`` holds besides a run lock's file."""
    return [p for p in Path(folder).iterdir() if p.name != LOCK_NAME]


def remove_artefacts(folder: Path, names: Iterable[str]) -> None:
    """Remove the files and folders ``names`` of ``folder`` (those that exist)."""
    for name in names:
        path = Path(folder) / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def undo_new_run(folder: Path, lock: RunLock, created: bool, names: Iterable[str]) -> None:
    """Remove what a run that failed at start-up wrote (``names``), so a retry is not
    blocked, release its lock, and remove the folder when it was created for the run and is
    now empty."""
    remove_artefacts(folder, names)
    lock.release()
    if created and not any(Path(folder).iterdir()):
        Path(folder).rmdir()


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (for the one-line errors about a run)."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def read_best(run: Path) -> dict[str, Any]:
    """``best.json`` of a run that :func:`select` has chosen from; ``ValueError`` when it has
    not (or the file is not one ``select`` wrote)."""
    path = Path(run) / BEST_FILE
    if not (path.is_file() and (Path(run) / BEST_MODEL_FILE).is_file()):
        raise ValueError(f"{run} has no best policy: run python -m train selfplay select "
                         f"--policy {run} first")
    try:
        chosen = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"corrupt {path}: {exc}") from exc
    if not isinstance(chosen, dict) or not {"first_seed", "serves", "player"} <= set(chosen):
        raise ValueError(f"{path} does not name a selected policy and its seeds")
    return chosen


def prepare_out(out: Path, kind: str, overwrite: bool = False) -> tuple[RunLock, bool]:
    """Create and lock ``out`` for a new run of ``kind`` (a key of ``ARTEFACTS``), or
    refuse (``ValueError``) when it is a file, holds anything and not ``overwrite``, holds
    something that is not a run, or a live process holds it. With ``overwrite`` the
    earlier run's artefacts are removed, nothing else. Returns the held lock and whether
    the folder was created here."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output path {out} exists and is not a folder")
    created = not out.exists()
    if out.is_dir() and folder_entries(out):
        is_run = any((out / name).exists() for name in ARTEFACTS[kind][:2])
        if not overwrite:
            what = "holds another run" if is_run else "is not empty"
            raise ValueError(f"output folder {out} {what}; pass --overwrite to replace it, "
                             f"--resume {out} to continue it, or choose another --out")
        if not is_run:
            raise ValueError(f"output folder {out} is not empty and is not a training run; "
                             "refusing to overwrite it")
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out).acquire()
    if overwrite:
        remove_artefacts(out, ARTEFACTS[kind])
    return lock, created
