"""Where a result came from: the package version and the git commit of its code."""

from __future__ import annotations

import os
import shlex
import subprocess
from collections.abc import Sequence
from pathlib import Path

__all__ = ["git_commit", "package_version", "portable_command"]


def package_version() -> str:
    """The installed drubble-gym's version (the package's own when not installed)."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("drubble-gym")
    except PackageNotFoundError:
        import drubble_gym

        return drubble_gym.__version__


def git_commit() -> str:
    """The commit of the git checkout holding the imported package, with ``-dirty``
    when tracked files differ from it; ``unknown`` outside a checkout."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def _relative(arg: str, cwd: str) -> str:
    """An absolute path (alone or after ``NAME=``) relative to ``cwd``; anything else as is."""
    name, sep, value = arg.partition("=")
    if sep and not name.startswith("-") and os.path.isabs(value):
        return f"{name}={os.path.relpath(value, cwd)}"
    return os.path.relpath(arg, cwd) if os.path.isabs(arg) else arg


def portable_command(prog: str, argv: Sequence[str], cwd: str | None = None) -> str:
    """The command line ``prog argv`` as it can be written into a committed file: every
    absolute path in it (``--out /abs/x``, ``--policy ppo=/abs/run``) relative to ``cwd``
    (the current folder), so that the file does not record the machine it was made on."""
    here = os.getcwd() if cwd is None else cwd
    return " ".join([prog, *(shlex.quote(_relative(str(a), here)) for a in argv)])
