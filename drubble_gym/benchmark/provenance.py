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


#: file kinds whose changes do not make a checkout's code dirty
NOT_CODE = ("csv", "md")


def git_commit(checkout: Path | None = None) -> str:
    """The commit of the git checkout holding the imported package, with ``-dirty``
    when tracked files other than results and prose (:data:`NOT_CODE`: CSV, Markdown)
    differ from it, so that a second result written beside a first one still names
    the code that made it; ``unknown`` outside a checkout. ``checkout``: a folder of
    another checkout instead."""
    here = Path(checkout) if checkout is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no", "--", ":(top)",
                                *(f":(top,exclude,glob)**/*.{ext}" for ext in NOT_CODE)],
                               capture_output=True, text=True, timeout=10)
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
