"""One writer per output folder: ``raptor demo`` and ``raptor sim`` lock the folder they write.

Two runs in one folder overwrite each other's truth log, capture and device symlinks (the
second demo's report then measured both robots). :class:`FolderLock` takes an exclusive
``flock`` on ``DIR/.raptor.lock`` for as long as the command runs and writes who holds it there;
a second command is refused at once with a message naming the holder. The kernel releases the
lock when the holder exits, however it exits (``kill -9`` included), so a stale lock file never
blocks anyone. The descriptor is not inherited by child processes.
"""

from __future__ import annotations

import fcntl
import os
import sys
import time
from pathlib import Path

from raptor.errors import RaptorError

LOCK_NAME = ".raptor.lock"


class FolderBusy(RaptorError):
    """Another command holds the folder."""


class FolderLock:
    """``with FolderLock(dir, "raptor demo"):`` — see the module docstring."""

    def __init__(self, folder: str | os.PathLike[str], what: str, option: str = "--out") -> None:
        self.folder = Path(folder)
        self.what = what
        self.option = option
        self._fd: int | None = None

    def acquire(self) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise FolderBusy(f"{self.option} {self.folder}: cannot write there: "
                             f"{exc.strerror}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 512, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise FolderBusy(f"{self.option} {self.folder} is in use by {holder}; wait for it "
                             f"to end or choose another {self.option}") from None
        os.ftruncate(fd, 0)
        stamp = time.strftime("%H:%M:%S UTC", time.gmtime())
        os.pwrite(fd, f"{self.what} (pid {os.getpid()}, since {stamp})\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.ftruncate(fd, 0)
            os.close(fd)

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def command_line() -> str:
    """How the running command was invoked, for the lock's holder line."""
    args = sys.argv[1:]
    return "raptor " + " ".join(args) if args else "raptor"
