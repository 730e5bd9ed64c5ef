"""One way to write a file atomically: readers see the old file or the whole new one, never a part.

Every writer goes through a temporary file with a unique name (:func:`tempfile.mkstemp`) in the destination's
folder (so the rename stays on one file system), flushed to disk and then renamed over the destination. Two
writers of the same path never share a temporary file (the last rename wins, each file whole), and a write that
fails removes its temporary file and leaves the old content in place.

- :func:`atomic_write`: bytes or text already in memory.
- :func:`atomic_path`: a context manager yielding the temporary path, for writers that take a file name
  (``cv2.imwrite``, ``zipfile``, safetensors; give ``suffix`` when the writer picks its format by extension).
- :func:`temp_beside` / :func:`commit`: the same two halves for a writer whose open and close are apart in time
  (:class:`pitchcal.video.VideoWriter`).
- :func:`open_append`: an append-only JSONL log (a resume file) whose last line a killed run or a full disk may
  have cut: the cut line is dropped before anything is appended, so every line stays one whole record.
- :func:`remove_orphans`: the temporary files a killed writer (``kill -9``, a power cut) left behind, removed by
  the next run that holds the folder's lock (:class:`pitchcal._lock.OutputLock`).
- :func:`is_disk_error`: the OSErrors of the file system as a whole (full, read-only, over quota), which end a
  run instead of failing one item after the other.

It also holds the one JSON Lines reader (:func:`read_jsonl`, with a policy for a bad line) and appender
(:func:`append_jsonl`, into a file :func:`open_append` opened).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["DISK_ERRNOS", "JsonlError", "append_jsonl", "atomic_path", "atomic_write", "commit", "is_disk_error",
           "iter_jsonl", "open_append", "read_jsonl", "remove_orphans", "temp_beside"]  # fmt: skip

FILE_MODE = 0o644
"""Mode of every file written here (``mkstemp`` alone makes 0600 files, which other users could not read)."""

DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS})
"""errnos that no later item of a batch can escape: the disk is full, over quota or read-only."""


def is_disk_error(e: BaseException) -> bool:
    """True for an OSError of the whole file system (:data:`DISK_ERRNOS`): a batch stops on it rather than
    recording the same failure for every item that follows."""
    return isinstance(e, OSError) and e.errno in DISK_ERRNOS


def temp_beside(path: str | Path, suffix: str = ".tmp") -> Path:
    """A new, empty, uniquely named file ``.<name>.<random><suffix>`` in ``path``'s folder (created if needed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    os.chmod(tmp, FILE_MODE)
    return Path(tmp)


def commit(tmp: str | Path, path: str | Path) -> None:
    """Flush ``tmp`` to disk and rename it to ``path`` (replacing it). ``tmp`` is removed when this fails."""
    try:
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        _name_file(e, path)
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; on a clean exit it replaces ``path``, on an exception it
    is removed (``path`` keeps its old content)."""
    try:
        tmp = temp_beside(path, suffix)
    except OSError as e:
        _name_file(e, path)
        raise
    try:
        yield tmp
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        _name_file(e, path)
        raise
    commit(tmp, path)


def _name_file(e: BaseException, path: str | Path) -> None:
    """An OSError without a file name (a failed ``write`` or ``fsync``) gets ``path``'s, for its error line."""
    if isinstance(e, OSError) and e.filename is None:
        e.filename = str(path)


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (text is encoded as UTF-8) to ``path`` atomically."""
    raw = data.encode() if isinstance(data, str) else data
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(raw)


class JsonlError(ValueError):
    """A JSON Lines file with a line that is not a JSON object (the message names the file and line)."""


def iter_jsonl(path: str | Path) -> Iterator[tuple[int, Any, str | None]]:
    """The lines of a JSON Lines file: (line number, the parsed value, None) or (line number, None, why it is not
    JSON); blank lines are passed over, bytes that are not UTF-8 spoil their line only. Each reader applies its
    own policy to what it gets (:func:`read_jsonl` for the two common ones).

    Raises:
        OSError: the file cannot be read.
    """
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                yield n, json.loads(line), None
            except json.JSONDecodeError as e:
                yield n, None, f"not JSON ({e.msg})"


def read_jsonl(path: str | Path, bad_lines: str = "skip") -> list[dict[str, Any]]:
    """The JSON objects of a JSON Lines file, in order (:func:`iter_jsonl`).

    Args:
        bad_lines: what a line that is not a JSON object does: ``skip`` (a resume file whose last line an
            interruption cut: the line is recomputed) or ``raise`` (:class:`JsonlError`: a user's input file,
            where a silent skip would lose data).

    Raises:
        OSError: the file cannot be read. JsonlError: with ``bad_lines="raise"``.
    """
    if bad_lines not in ("skip", "raise"):
        raise ValueError(f"bad_lines must be 'skip' or 'raise', got {bad_lines!r}")
    out: list[dict[str, Any]] = []
    for n, rec, why in iter_jsonl(path):
        if isinstance(rec, dict):
            out.append(rec)
        elif bad_lines == "raise":
            raise JsonlError(f"{path}:{n}: {why or 'not a JSON object'}")
    return out


def append_jsonl(f: IO[str], records: Iterable[dict[str, Any]]) -> None:
    """Append records to an open JSON Lines file, one line each, flushed: a kill loses at most a partial last
    line, which :func:`read_jsonl` passes over on resume."""
    for rec in records:
        f.write(json.dumps(rec) + "\n")
    f.flush()
def open_append(path: str | Path) -> IO[str]:
    """``path`` opened to append text lines (created when missing); a last line without its newline (a run killed
    mid-write, a full disk) is cut off first, so that the next line appended is not glued to it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+b") as f:
        size = f.seek(0, os.SEEK_END)
        if size:
            f.seek(size - 1)
            if f.read(1) != b"\n":
                f.truncate(_after_last_newline(f, size))
    return open(path, "a", encoding="utf-8")  # noqa: SIM115 - returned to the caller, who closes it


def _after_last_newline(f: IO[bytes], size: int) -> int:
    """The offset just after the last newline of the first ``size`` bytes of ``f`` (0 without one), read from
    the end in 64 KiB steps."""
    end = size
    while end > 0:
        start = max(0, end - 65536)
        f.seek(start)
        i = f.read(end - start).rfind(b"\n")
        if i >= 0:
            return start + i + 1
        end = start
    return 0


_TEMP_NAME = re.compile(r"\..+\.[a-z0-9_]{8}(\.faststart)?\.tmp(\.[A-Za-z0-9]+)?")
"""The names :func:`temp_beside` gives (``.<name>.<8 random characters>[.faststart].tmp[.<ext>]``)."""


def remove_orphans(folder: str | Path) -> int:
    """Remove the temporary files of dead writers in ``folder`` and its subfolders one level down; the number
    removed. Only for a caller that is the folder's only writer (it holds its lock): a live writer's temporary
    file has the same name."""
    folder = Path(folder)
    n = 0
    try:
        entries = list(os.scandir(folder))
        for sub in [e for e in entries if e.is_dir(follow_symlinks=False)]:
            entries += list(os.scandir(sub.path))
    except OSError:
        return 0
    for e in entries:
        if _TEMP_NAME.fullmatch(e.name) and e.is_file(follow_symlinks=False):
            with contextlib.suppress(OSError):
                os.unlink(e.path)
                n += 1
    return n
