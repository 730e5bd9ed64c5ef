"""Run keys and resume: what a command's outputs depend on, and which earlier outputs a new run may keep.

One scheme serves ``pitchcal calibrate``, ``pitchcal video`` and ``pitchcal synth``: a run's key is the
:func:`digest` of a settings document (everything its outputs depend on, the package version among them), held as
a :class:`RunKey`; an earlier output is kept only when the key stored with it is this run's
(:meth:`RunKey.owns`), so new weights or settings in the same output folder recompute instead of mixing two sets.
Where each command keeps its key:

- ``calibrate``: every results.jsonl record carries ``run_key`` (:func:`run_key`: the weights' bytes, the
  Calibrator's settings, the output size; :func:`resumable` / :func:`done_records` read them back), and
  summary.json the run's.
- ``video``: raw.jsonl's first line ``{"meta": {...}}`` is the settings document itself (the input, its size,
  ``every``, the keyframe settings and the Calibrator's key as ``detector``); it belongs to a run whose document
  has the same digest (:meth:`RunKey.holding`).
- ``synth``: the sidecar ``DIR/.synth-run`` holds ``run_key`` and the document (seed, SynthConfig, version).

A key may also accept the keys earlier versions of pitchcal wrote for the same settings (:attr:`RunKey.earlier`),
so that their outputs still resume. :func:`calibrator_spec` is the Calibrator's settings as keyword arguments (a
Ray worker rebuilds it from them).
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pitchcal._io import read_jsonl

log = logging.getLogger(__name__)

__all__ = ["CALIBRATOR_SETTINGS", "RESULTS_NAME", "RESULT_SETTINGS", "RETRIED_REASONS", "RunKey", "build_calibrator",
           "calibrator_settings", "calibrator_spec", "digest", "done_records", "read_records", "resumable",
           "run_key", "take_over"]  # fmt: skip

RESULTS_NAME = "results.jsonl"
RETRIED_REASONS = ("UNEXPECTED", "WRITE_FAILED", "UNREADABLE_IMAGE")
"""Failures a resumed run tries again (a bug, a full disk, a file being copied); calibration failures stay."""

CALIBRATOR_SETTINGS = ("weights_keypoints", "weights_lines", "solver", "input_wh", "min_keypoint_confidence",
                       "min_line_confidence", "use_lines", "lines_below", "flip_test", "refine_image",
                       "min_confidence", "backend", "batch_size", "precision", "flip_below")  # fmt: skip
"""The Calibrator's arguments that are also its attributes: what rebuilds it elsewhere (a Ray worker)."""
RESULT_SETTINGS = tuple(k for k in CALIBRATOR_SETTINGS
                        if k not in ("weights_keypoints", "weights_lines", "batch_size", "flip_below"))  # fmt: skip
"""Those a result depends on besides the weights' bytes (the model-batch size does not): the run key's.
``flip_below`` joins them only where it selects images (:func:`calibrator_settings`)."""
WEIGHTS = ("weights_keypoints", "weights_lines")


def digest(settings: Mapping[str, Any]) -> str:
    """The key of a settings document: the first 16 hex digits of the SHA-256 of its canonical JSON (keys sorted,
    tuples and other iterables as lists), so equal documents give equal keys wherever they were made.

    >>> digest({"seed": 0, "wh": (960, 540)}) == digest({"wh": [960, 540], "seed": 0})
    True
    """
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=list).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class RunKey:
    """A run's key (``value``, what it writes beside its outputs) and ``earlier``: the keys that earlier versions
    of pitchcal wrote for the same settings, whose outputs this run still takes as its own."""

    value: str
    earlier: tuple[str, ...] = ()

    @classmethod
    def of(cls, settings: Mapping[str, Any], earlier: Iterable[str] = ()) -> RunKey:
        """The key of a settings document (:func:`digest`)."""
        return cls(digest(settings), tuple(earlier))

    def owns(self, stored: object) -> bool:
        """Whether the key stored with an earlier output (a string, or anything a damaged file holds) is this
        run's: its outputs may be kept."""
        return isinstance(stored, str) and (stored == self.value or stored in self.earlier)

    def holding(self, settings: Mapping[str, Any], field: str) -> RunKey:
        """The key of a run whose settings document holds this key under ``field`` (``video``'s raw.jsonl head
        holds the Calibrator's as ``detector``), accepting the documents that hold one of its earlier keys."""
        return RunKey(digest({**settings, field: self.value}),
                      tuple(digest({**settings, field: e}) for e in self.earlier))  # fmt: skip


def calibrator_settings(calibrator: Any, size: tuple[int, int] | None) -> dict[str, Any]:
    """What a Calibrator's results depend on, as a settings document: the package version, the SHA-256 of each
    weights file (None without one: the embedded model), the settings of :data:`RESULT_SETTINGS` (their
    ``repr``), the tall frames' input where it has one (:data:`pitchcal.pipeline.networks.TALL_INPUT_WH`) and the
    output size."""
    import pitchcal

    doc: dict[str, Any] = {"version": pitchcal.__version__}
    doc.update((attr, _file_sha256(getattr(calibrator, attr, None))) for attr in WEIGHTS)
    doc.update((attr, repr(getattr(calibrator, attr, None))) for attr in RESULT_SETTINGS)
    if getattr(calibrator, "flip_adaptive", False):  # else the results are those of the flip test on every image
        doc["flip_below"] = repr(calibrator.flip_below)  # (or of none): their key stays the one pitchcal wrote
    tall = getattr(calibrator, "tall_input_wh", None)
    if tall is not None:  # else every image goes through the trained input: the key stays the one pitchcal wrote
        doc["tall_input_wh"] = list(tall)
    doc["size"] = list(size) if size else None
    return doc


def run_key(calibrator: Any, size: tuple[int, int] | None) -> RunKey:
    """The key of a Calibrator's results at an output ``size`` (:func:`calibrator_settings`); it also accepts the
    key of the same settings in the form pitchcal wrote until 2026-12-24 (:func:`_key_before_digest`), unless tall
    frames have their own input (which that form's runs did not have)."""
    settings = calibrator_settings(calibrator, size)
    if "tall_input_wh" in settings:  # newer than that form: its runs sent tall frames through the trained input
        return RunKey.of(settings)
    return RunKey.of(settings, (_key_before_digest(settings, size),))


def _file_sha256(path: Any) -> str | None:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest() if path and Path(path).is_file() else None


def _key_before_digest(settings: Mapping[str, Any], size: tuple[int, int] | None) -> str:
    """The run key of the same settings as pitchcal computed it before :func:`digest` (a hash over the version,
    each weights file's SHA-256, ``attr=repr`` of each setting and the size): the key of results.jsonl records
    and raw.jsonl heads that earlier versions wrote, so that they still resume."""
    h = hashlib.sha256(str(settings["version"]).encode())
    for attr in WEIGHTS:
        h.update(attr.encode())
        if settings[attr] is not None:
            h.update(bytes.fromhex(settings[attr]))
    for attr in RESULT_SETTINGS:
        h.update(f"{attr}={settings[attr]}".encode())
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


def done_records(
    records: list[dict[str, Any]], out: Path, key: RunKey | str | None = None
) -> dict[str, dict[str, Any]]:
    """Of an earlier run's records, those this run ``key`` owns (a string: that key only; None: any): ids with a
    camera whose file exists, or with a recorded calibration failure (not one of :data:`RETRIED_REASONS`). The
    last record of an id wins."""
    owner = RunKey(key) if isinstance(key, str) else key
    done: dict[str, dict[str, Any]] = {}
    for rec in records:
        fid = rec["id"]
        if owner is not None and not owner.owns(rec.get("run_key", rec.get("signature"))):  # "signature": < 2026-12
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
    this_run: RunKey,
    inputs: Mapping[str, Path],
    overlay: bool,
    with_keypoints: bool,
    note: Callable[[str], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """The earlier results in ``out`` this run can keep: those ``this_run`` owns, with the overlays when
    ``overlay`` asks for them, the keypoints when ``with_keypoints``. ``note`` is told once how many are computed
    again."""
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


def take_over(done: dict[str, dict[str, Any]], this_run: RunKey) -> list[dict[str, Any]]:
    """The kept records of ``done`` stored under another key ``this_run`` owns (an earlier pitchcal's), now under
    ``this_run.value`` (in ``done`` too): the caller appends them again, so that results.jsonl's last record of
    each id names the key summary.json does."""
    moved = [{**r, "run_key": this_run.value} for r in done.values() if r.get("run_key") != this_run.value]
    done.update((r["id"], r) for r in moved)
    return moved
