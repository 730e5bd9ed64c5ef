"""Reading a detector's or tracker's output: CSV tables (Excel's too) and MOT files, frames made 0-based.

Trackers and spreadsheets disagree on small things that otherwise turn into wrong answers: Excel writes a
byte-order mark and, in many locales, ``;`` separators; MOT files have no header and count frames from 1, while
``pitchcal video`` counts decoded frames from 0. Everything read here is converted to video frame indices
(0-based) and foot points in image pixels; anything that cannot be read is a :class:`PlayersInputError` naming
the file, line and value.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["MOT_FIELDS", "Detections", "PlayersInputError", "read_detections", "read_table"]

FloatArray = np.ndarray

MOT_FIELDS = ["frame", "id", "x", "y", "bb_left", "bb_top", "bb_width", "bb_height", "conf"]
"""Columns of a MOT file once read: ``frame`` 0-based, ``x, y`` the foot point (bottom centre of the box)."""


class PlayersInputError(ValueError):
    """An input file that cannot be used as asked (the message is one line meant for the user)."""


@dataclass
class Detections:
    """Points in image pixels, one per row of the input.

    Attributes:
        uv: (N, 2) pixels (NaN where the row has none). frame: (N,) 0-based video frame indices, or None when
            the input has no frame column. track_id: (N,) track ids as text ("" when none), or None.
        fields, rows: the input's columns and rows (MOT rows as :data:`MOT_FIELDS`), kept for the output.
    """

    uv: FloatArray
    frame: np.ndarray | None
    track_id: list[str] | None
    fields: list[str]
    rows: list[dict[str, str]]

    def __len__(self) -> int:
        return len(self.rows)


def _decode(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise PlayersInputError(f"cannot read {path}: {e.strerror or e}") from None
    try:
        return raw.decode("utf-8-sig")  # Excel's byte-order mark
    except UnicodeDecodeError:
        raise PlayersInputError(f"{path} is not a text file (a CSV or MOT file was expected)") from None


def _delimiter(header: str) -> str:
    counts = {d: header.count(d) for d in (",", ";", "\t")}
    return max(counts, key=lambda d: counts[d]) if any(counts.values()) else ","


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_table(path: str | Path) -> tuple[list[str], list[dict[str, str]]]:
    """A CSV with a header row (``,``, ``;`` or tab separated, with or without a byte-order mark) -> (columns,
    rows); values stripped. A header made of numbers is refused: that is a MOT file or a CSV without header."""
    p = Path(path)
    text = _decode(p)
    lines = text.splitlines()
    first = next((ln for ln in lines if ln.strip()), None)
    if first is None:
        raise PlayersInputError(f"{p} is empty or has no header row")
    delim = _delimiter(first)
    reader = csv.DictReader(io.StringIO(text), delimiter=delim)
    names = [f.strip() for f in (reader.fieldnames or [])]
    if names and all(_is_number(n) for n in names if n):
        raise PlayersInputError(
            f"{p} has no header row (its first line is numbers): a MOT file? give --format mot"
        )
    rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k} for r in reader]
    return names, rows


def _frame_of(value: str, path: Path, line: int, column: str) -> int:
    try:
        f = float(value)
    except ValueError:
        f = math.nan
    if not math.isfinite(f) or f != int(f):
        raise PlayersInputError(f"{path} line {line}: {column} {value!r} is not a whole frame number")
    return int(f)


def _float_of(value: str | None, path: Path, line: int, column: str) -> float:
    if value in (None, ""):
        return math.nan
    try:
        return float(value)
    except ValueError:
        raise PlayersInputError(f"{path} line {line}: {column} {value!r} is not a number") from None


def _rebase(frames: np.ndarray, frame_base: int, path: Path) -> np.ndarray:
    if frame_base not in (0, 1):
        raise PlayersInputError(f"frame base must be 0 or 1, got {frame_base}")
    out = frames - frame_base
    if len(out) and out.min() < 0:
        raise PlayersInputError(
            f"{path} has frame {int(frames.min())} though its frames count from {frame_base}: give --frame-base 0"
        )
    return out


def _read_csv(
    p: Path, x_column: str, y_column: str, frame_column: str | None, id_column: str | None, frame_base: int
) -> Detections:
    fields, rows = read_table(p)
    for col in (x_column, y_column):
        if col not in fields:
            raise PlayersInputError(f"{p} has no column {col!r} (columns: {', '.join(fields)})")
    uv = np.array(
        [[_float_of(r.get(x_column), p, n, x_column), _float_of(r.get(y_column), p, n, y_column)]
         for n, r in enumerate(rows, 2)], dtype=np.float64,
    ).reshape(-1, 2)  # fmt: skip
    frame = None
    if frame_column is not None and frame_column in fields:
        raw = np.array(
            [_frame_of(r.get(frame_column, ""), p, n, frame_column) for n, r in enumerate(rows, 2)]
        )
        frame = _rebase(raw.astype(np.int64).reshape(-1), frame_base, p)
    ids = [r.get(id_column, "") for r in rows] if id_column is not None and id_column in fields else None
    return Detections(uv, frame, ids, fields, rows)


def _read_mot(p: Path, frame_base: int) -> Detections:
    text = _decode(p)
    rows: list[dict[str, str]] = []
    frames, uv = [], []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        vals = [v.strip() for v in line.replace(";", ",").split(",")]
        if len(vals) < 6:
            raise PlayersInputError(
                f"{p} line {n}: a MOT line has at least 6 values (frame,id,x,y,w,h), got {len(vals)}"
            )
        if n == 1 and not _is_number(vals[0]):
            raise PlayersInputError(f"{p} starts with a header row: not a MOT file? give --format csv")
        f = _frame_of(vals[0], p, n, "frame")
        left, top, w, h = (_float_of(v, p, n, c) for v, c in zip(vals[2:6], MOT_FIELDS[4:8], strict=True))
        foot = (left + w / 2, top + h)  # the bottom centre of the box: where the player stands
        frames.append(f)
        uv.append(foot)
        rows.append({"frame": "", "id": vals[1], "x": f"{foot[0]:.2f}", "y": f"{foot[1]:.2f}", "bb_left": vals[2],
                     "bb_top": vals[3], "bb_width": vals[4], "bb_height": vals[5],
                     "conf": vals[6] if len(vals) > 6 else ""})  # fmt: skip
    fr = _rebase(np.array(frames, dtype=np.int64), frame_base, p)
    for r, f in zip(rows, fr, strict=True):
        r["frame"] = str(int(f))
    return Detections(
        np.array(uv, dtype=np.float64).reshape(-1, 2), fr, [r["id"] for r in rows], list(MOT_FIELDS), rows
    )


def read_detections(
    path: str | Path,
    format: str = "csv",
    frame_base: int | None = None,
    x_column: str = "x",
    y_column: str = "y",
    frame_column: str | None = "frame",
    id_column: str | None = "id",
) -> Detections:
    """Read detections (foot points in pixels) from a CSV or a MOT file.

    Args:
        path: the file. format: ``"csv"`` (a header row; ``x_column``, ``y_column`` the foot point, optional
            ``frame_column`` and ``id_column``) or ``"mot"`` (``frame,id,bb_left,bb_top,bb_width,bb_height,...``,
            no header; the foot point is the bottom centre of the box).
        frame_base: what the file's first frame is called: 0 (default for CSV, as ``pitchcal video``) or 1
            (default for MOT). Frames are returned 0-based.
    """
    p = Path(path)
    if not p.is_file():
        raise PlayersInputError(f"no such file: {p}")
    if format == "mot":
        return _read_mot(p, 1 if frame_base is None else frame_base)
    if format != "csv":
        raise PlayersInputError(f"unknown format {format!r} (csv or mot)")
    return _read_csv(p, x_column, y_column, frame_column, id_column, 0 if frame_base is None else frame_base)
