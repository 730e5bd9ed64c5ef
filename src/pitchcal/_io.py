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

It also holds the one JSON Lines reader (:func:`read_jsonl`, with a policy for a bad line) and appender.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["JsonlError", "append_jsonl", "atomic_path", "atomic_write", "commit", "read_jsonl", "temp_beside"]

FILE_MODE = 0o644
"""Mode of every file written here (``mkstemp`` alone makes 0600 files, which other users could not read)."""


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
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; on a clean exit it replaces ``path``, on an exception it
    is removed (``path`` keeps its old content)."""
    tmp = temp_beside(path, suffix)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    commit(tmp, path)


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (text is encoded as UTF-8) to ``path`` atomically."""
    raw = data.encode() if isinstance(data, str) else data
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(raw)


class JsonlError(ValueError):
    """A JSON Lines file with a line that is not a JSON object (the message names the file and line)."""


def read_jsonl(path: str | Path, bad_lines: str = "skip") -> list[dict[str, Any]]:
    """The JSON objects of a JSON Lines file, in order; blank lines are passed over.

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
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                rec, why = None, f"not JSON ({e.msg})"
            else:
                why = "not a JSON object"
            if isinstance(rec, dict):
                out.append(rec)
            elif bad_lines == "raise":
                raise JsonlError(f"{path}:{n}: {why}")
    return out


def append_jsonl(f: IO[str], records: Iterable[dict[str, Any]]) -> None:
    """Append records to an open JSON Lines file, one line each, flushed: a kill loses at most a partial last
    line, which :func:`read_jsonl` passes over on resume."""
    for rec in records:
        f.write(json.dumps(rec) + "\n")
    f.flush()
