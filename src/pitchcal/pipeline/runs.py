"""Run keys and resume: what a result depends on, and which earlier results a new run may keep.

One run key serves ``pitchcal calibrate`` (per record in results.jsonl) and ``pitchcal video`` (raw.jsonl): the
weights' bytes, the Calibrator's settings, the output size and the package version. A resumed run keeps only the
results of its own key, so new weights or settings in the same output folder recompute instead of mixing two
models' cameras. :func:`calibrator_spec` is the same settings as keyword arguments (a Ray worker rebuilds the
Calibrator from them).
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pitchcal._io import read_jsonl

log = logging.getLogger(__name__)

__all__ = ["CALIBRATOR_SETTINGS", "RESULTS_NAME", "RESULT_SETTINGS", "RETRIED_REASONS", "build_calibrator",
           "calibrator_spec", "done_records", "read_records", "resumable", "run_key"]  # fmt: skip

RESULTS_NAME = "results.jsonl"
RETRIED_REASONS = ("UNEXPECTED", "WRITE_FAILED", "UNREADABLE_IMAGE")
"""Failures a resumed run tries again (a bug, a full disk, a file being copied); calibration failures stay."""

CALIBRATOR_SETTINGS = ("weights_keypoints", "weights_lines", "solver", "input_wh", "min_keypoint_confidence",
                       "min_line_confidence", "use_lines", "lines_below", "flip_test", "refine_image",
                       "min_confidence", "backend", "batch_size", "precision")  # fmt: skip
"""The Calibrator's arguments that are also its attributes: what rebuilds it elsewhere (a Ray worker)."""
RESULT_SETTINGS = tuple(k for k in CALIBRATOR_SETTINGS if k not in ("weights_keypoints", "weights_lines", "batch_size"))
"""Those a result depends on besides the weights' bytes (the model-batch size does not): the run key's."""


def run_key(calibrator: Any, size: tuple[int, int] | None) -> str:
    """What a result depends on: the weights' bytes, the Calibrator's settings, the output size and the version."""
    import pitchcal

    h = hashlib.sha256(pitchcal.__version__.encode())
    for attr in ("weights_keypoints", "weights_lines"):
        w = getattr(calibrator, attr, None)
        h.update(attr.encode())
        if w and Path(w).is_file():
            h.update(hashlib.sha256(Path(w).read_bytes()).digest())
    for attr in RESULT_SETTINGS:
        h.update(f"{attr}={getattr(calibrator, attr, None)!r}".encode())
    h.update(f"size={size!r}".encode())
    return h.hexdigest()[:16]


def calibrator_spec(calibrator: Any) -> dict[str, Any]:
    """The keyword arguments that build the same Calibrator elsewhere (a Ray worker): weights and settings."""
    spec = {k: getattr(calibrator, k) for k in CALIBRATOR_SETTINGS if hasattr(calibrator, k)}
    spec["device"] = str(getattr(calibrator, "device", "cpu"))
    return spec


def build_calibrator(spec: dict[str, Any]) -> Any:
    """A Calibrator from :func:`calibrator_spec`'s keyword arguments."""
    from pitchcal.pipeline.calibrator import Calibrator

    return Calibrator(**spec)


def read_records(out: Path) -> list[dict[str, Any]]:
    """The records of ``out``'s results.jsonl with an ``id``, in order (none without a file; a line cut by an
    interruption is passed over)."""
    path = out / RESULTS_NAME
    if not path.exists():
        return []
    records = []
    for rec in read_jsonl(path, bad_lines="skip"):
        if "id" in rec:
            rec["id"] = str(rec["id"])
            records.append(rec)
    return records


def done_records(records: list[dict[str, Any]], out: Path, key: str | None = None) -> dict[str, dict[str, Any]]:
    """Of an earlier run's records, those with this run ``key`` (any, when None): ids with a camera whose file
    exists, or with a recorded calibration failure (not one of :data:`RETRIED_REASONS`). The last record of an id
    wins."""
    done: dict[str, dict[str, Any]] = {}
    for rec in records:
        fid = rec["id"]
        if key is not None and rec.get("run_key", rec.get("signature")) != key:  # "signature": before 2026-12
            continue
        if rec.get("found") and not _camera_file_exists(out, fid):
            continue
        if not rec.get("found") and str(rec.get("reason") or "").startswith(RETRIED_REASONS):
            done.pop(fid, None)
            continue
        done[fid] = rec
    return done


def _camera_file_exists(out: Path, fid: str) -> bool:
    """Whether an id's camera file exists; an id no file can be named after (a NUL byte) has none."""
    try:
        return (out / f"camera_{fid}.json").exists()
    except (ValueError, OSError):
        return False


def resumable(
    out: Path,
    this_run: str,
    inputs: Mapping[str, Path],
    overlay: bool,
    with_keypoints: bool,
    note: Callable[[str], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """The earlier results in ``out`` this run can keep: the same run key, the overlays when ``overlay`` asks for
    them, the keypoints when ``with_keypoints``. ``note`` is told once how many are computed again."""
    records = read_records(out)  # read once: this run's records, and all of them for the stale count
    done = done_records(records, out, this_run)
    if overlay:  # a camera of a run without --overlay gets its pictures now
        done = {k: r for k, r in done.items() if not r.get("found") or (out / f"{k}_overlay.png").exists()}
    if with_keypoints:  # results of a run without --keypoints-out lack the points
        done = {k: r for k, r in done.items() if "keypoints" in r or r.get("image_wh") is None}
    stale = [fid for fid in done_records(records, out) if fid in inputs and fid not in done]
    if stale and note is not None:
        note(f"note: {len(stale)} earlier result(s) in {out} came from other weights or settings; computing them again")
    return done
