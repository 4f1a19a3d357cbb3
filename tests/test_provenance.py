"""The commit a result records: dirty only when code differs from it."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from drubble_gym.benchmark.provenance import git_commit

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(repo, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def test_a_result_beside_another_still_names_clean_code(tmp_path):
    repo = tmp_path / "repo"
    (repo / "pkg").mkdir(parents=True)
    (repo / "leaderboard").mkdir()
    (repo / "pkg" / "code.py").write_text("x = 1\n")
    (repo / "leaderboard" / "a.csv").write_text("a\n")
    (repo / "README.md").write_text("# r\n")
    _git(repo, "init", "-q")
    _git(repo, "add", "-A")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    head = _git(repo, "rev-parse", "HEAD")
    assert git_commit(repo / "pkg") == head
    # a result written beside the first, and the prose: still the same code
    (repo / "leaderboard" / "a.csv").write_text("b\n")
    (repo / "README.md").write_text("# s\n")
    (repo / "new.py").write_text("untracked\n")
    assert git_commit(repo / "pkg") == head
    # a change to the code, anywhere in the checkout: dirty
    (repo / "pkg" / "code.py").write_text("x = 2\n")
    assert git_commit(repo / "pkg") == head + "-dirty"
    assert git_commit(tmp_path) == "unknown"
