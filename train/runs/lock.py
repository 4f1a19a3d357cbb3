"""A lock on a run folder, held while a training process uses it.

``RunLock(folder).acquire()`` takes an exclusive ``fcntl.flock`` on
``folder/.train.lock`` and writes the holder's pid into it; a second process
gets :class:`RunInUseError` naming that pid. The kernel drops the lock when its
process dies, so the file a killed run leaves behind does not block the next
one. ``release()`` removes the file and drops the lock.

"""

from __future__ import annotations

import fcntl
import os
import sys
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
