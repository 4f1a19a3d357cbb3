"""Where a result came from: the package version and the git commit of its code."""

from __future__ import annotations

import subprocess
from pathlib import Path

__all__ = ["git_commit", "package_version"]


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
