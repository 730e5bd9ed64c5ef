"""One writer per output folder: a lock file that a second run on the same folder finds held, at once.

Schedulers retry jobs and sometimes start two at once; two ``pitchcal calibrate`` runs on one ``--out`` would both
append every result to results.jsonl. :class:`OutputLock` makes the second one stop before it writes anything.

How it works: the lock is an ``fcntl.flock`` on ``<folder>/.pitchcal.lock``, taken without waiting. The kernel
holds it, so a run that dies in any way (even ``kill -9``) releases it with its last file descriptor: the file it
leaves behind is stale and the next run takes it over atomically (it gets the flock) and writes its own pid and
host into it. The file's text (pid, host, command, start time) is only there to tell the user who holds the
folder. Processes forked by the owner (calibration workers) close their copy at fork, so an orphaned worker never
keeps a dead run's folder locked. On release the file is removed; a taker checks, after it got the flock, that the
file it locked is still the one at the path, so a removal racing a new taker never gives the folder two owners.

Taking the lock also removes the temporary files (:func:`pitchcal._io.remove_orphans`) a killed run left behind.

A lock is re-entrant within one process (a command and the library function it calls may both take it).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import threading
import time
from pathlib import Path
from types import TracebackType

from pitchcal._io import remove_orphans

__all__ = ["LOCK_NAME", "OutputBusy", "OutputLock", "read_owner"]

LOCK_NAME = ".pitchcal.lock"
"""The lock file's name inside the output folder."""

_held: dict[str, tuple[int, int]] = {}  # folder realpath -> (fd, depth) held by this process
_held_guard = threading.Lock()


class OutputBusy(RuntimeError):
    """Another live run holds the output folder (the message names its pid and host)."""

    def __init__(self, folder: Path, owner: dict[str, object] | None) -> None:
        who = "another pitchcal run"
        if owner:
            who = f"pitchcal (pid {owner.get('pid')} on {owner.get('host')}, since {owner.get('started')})"
        super().__init__(
            f"{folder} is in use by {who}; wait for it to finish or give another output folder "
            f"(lock file {folder / LOCK_NAME})"
        )
        self.folder, self.owner = folder, owner


def read_owner(folder: str | Path) -> dict[str, object] | None:
    """The owner recorded in ``folder``'s lock file (pid, host, command, started); None without a readable one."""
    try:
        data = json.loads((Path(folder) / LOCK_NAME).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _close_in_child() -> None:
    """After a fork: the child drops its copies of the lock descriptors (the parent's keep the locks)."""
    for fd, _depth in list(_held.values()):
        try:
            os.close(fd)
        except OSError:
            pass
    _held.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_in_child)


def _remove_empty(folders: list[Path]) -> None:
    """Remove those of ``folders`` (innermost first) that are still empty."""
    for d in folders:
        try:
            d.rmdir()
        except OSError:
            return


class OutputLock:
    """``with OutputLock(folder):`` this process is the folder's only pitchcal writer, or :class:`OutputBusy` is
    raised at once (nothing written). The folder is created when missing; an OSError (a read-only or full file
    system) propagates."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self._key: str | None = None
        self._created: list[Path] = []  # the folders acquire made, innermost first

    def acquire(self) -> OutputLock:
        missing = [d for d in (self.folder, *self.folder.parents) if not d.exists()]
        self.folder.mkdir(parents=True, exist_ok=True)
        key = os.path.realpath(self.folder)
        with _held_guard:
            if key in _held:  # re-entrant: this process holds it already
                fd, depth = _held[key]
                _held[key] = (fd, depth + 1)
                self._key = key
                return self
            try:
                fd = self._take(self.folder / LOCK_NAME)
            except BaseException:
                _remove_empty(missing)
                raise
            _held[key] = (fd, 1)
            self._key = key
            self._created = missing
        remove_orphans(self.folder)  # the only writer now: a temporary file here is a killed run's
        return self

    def _take(self, path: Path) -> int:
        for _ in range(20):  # each retry follows a release that removed the file between our open and flock
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                os.close(fd)
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise OutputBusy(self.folder, read_owner(self.folder)) from None
                raise
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            try:
                self._record(fd)
            except BaseException:
                os.close(fd)
                raise
            return fd
        raise OutputBusy(self.folder, read_owner(self.folder))

    @staticmethod
    def _record(fd: int) -> None:
        """Write this process's pid, host, command and start time into the locked file (a stale one's text is
        replaced)."""
        owner = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])[:500],
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(owner) + "\n").encode(), 0)

    def release(self) -> None:
        key, self._key = self._key, None
        if key is None:
            return
        with _held_guard:
            if key not in _held:
                return
            fd, depth = _held[key]
            if depth > 1:
                _held[key] = (fd, depth - 1)
                return
            del _held[key]
            try:  # removed while still locked: a taker that opened it before sees another inode and retries
                (self.folder / LOCK_NAME).unlink(missing_ok=True)
            except OSError:
                pass
            os.close(fd)
            _remove_empty(self._created)  # a run that failed before writing anything leaves no folder behind

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()
