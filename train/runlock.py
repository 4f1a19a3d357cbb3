"""A lock on a run folder, held while a training process uses it.

``RunLock(folder).acquire()`` takes an exclusive ``fcntl.flock`` on
``folder/.train.lock`` and writes the holder's pid into it; a second process
gets :class:`RunInUseError` naming that pid. The kernel drops the lock when its
process dies, so the file a killed run leaves behind does not block the next
one. ``release()`` removes the file and drops the lock.

``folder_entries``, ``remove_artefacts`` and ``undo_new_run`` are what a trainer needs
around the lock: what a folder holds besides the lock file, and the removal of what a run
that failed at start-up wrote.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import sys
from collections.abc import Iterable
from pathlib import Path

LOCK_NAME = ".train.lock"


class RunInUseError(RuntimeError):
    """The run folder is locked by another live process."""

    def __init__(self, folder: Path, holder: str) -> None:
        self.folder, self.holder = Path(folder), holder
        super().__init__(f"run folder {folder} is in use by another training process "
                         f"({holder or 'pid unknown'}); wait for it to end or stop it first")


class RunLock:
    """Exclusive lock of one run folder (the folder must exist)."""

    def __init__(self, folder: str | Path) -> None:
        self.path = Path(folder) / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.read(fd, 4096).decode(errors="replace").strip()
                os.close(fd)
                raise RunInUseError(self.path.parent, holder) from None
            # its previous holder may have removed the file between our open and flock
            try:
                current = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                current = False
            if current:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}: {' '.join(sys.argv)}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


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
