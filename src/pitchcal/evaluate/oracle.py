"""The solver over many frames of annotations: oracle inputs (keypoints, line and conic points derived from the
polylines), the detector simulation (:class:`Perturbation`), per-frame records and the summary. Used by
``pitchcal calibrate-annotations`` / ``calibrate-keypoints`` and the bench; it sits beside the solver
(:mod:`pitchcal.calibrate`), which knows nothing of annotations or files.

Only :func:`run_frame_safely` catches exceptions (the per-frame loop of a batch), turning them into
``reason = UNEXPECTED`` with the exception type, so one bad frame never stops a run.
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal._io import atomic_write, is_disk_error, iter_jsonl
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.core import calibrate
from pitchcal.calibrate.result import CalibrationResult, FailReason
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_KEYPOINTS, Marking

log = logging.getLogger(__name__)
FloatArray = np.ndarray


@dataclass(frozen=True)
class Perturbation:
    """The detector simulation: Gaussian noise (px) on every keypoint and line point, independent keypoint
    dropout, and outliers (a keypoint moved to a uniform random place in the image). One seed per run; each
    frame draws from ``(seed, crc32(id))`` so results do not depend on the worker order."""

    noise_px: float = 0.0
    dropout: float = 0.0
    outliers: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        return self.noise_px > 0 or self.dropout > 0 or self.outliers > 0

    def rng(self, frame_id: str) -> np.random.Generator:
        return np.random.default_rng([self.seed, zlib.crc32(frame_id.encode())])


def perturb(
    keypoints: FloatArray,
    markings: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    p: Perturbation,
    rng: np.random.Generator,
) -> tuple[FloatArray, dict[Marking, FloatArray]]:
    """Apply :class:`Perturbation` to (57, 3) keypoints and per-class (N, 2) points (copies returned)."""
    kp = np.array(keypoints, dtype=np.float64)
    present = np.isfinite(kp[:, 0])
    if p.noise_px > 0:
        kp[:, :2] += rng.normal(0.0, p.noise_px, (NUM_KEYPOINTS, 2))
    drop = rng.random(NUM_KEYPOINTS) < p.dropout
    move = (rng.random(NUM_KEYPOINTS) < p.outliers) & present & ~drop
    kp[move, 0] = rng.uniform(0, image_wh[0], int(move.sum()))
    kp[move, 1] = rng.uniform(0, image_wh[1], int(move.sum()))
    kp[drop] = np.nan
    out: dict[Marking, FloatArray] = {}
    for m in sorted(markings, key=lambda m: m.value):
        pts = np.array(markings[m], dtype=np.float64)
        if p.noise_px > 0:
            pts = pts + rng.normal(0.0, p.noise_px, pts.shape)
        out[m] = pts
    return kp, out


@dataclass(frozen=True)
class FrameInput:
    """What one frame feeds the engine."""

    frame_id: str
    keypoints: FloatArray  # (57, 3)
    lines: dict[Marking, FloatArray]
    conics: dict[Marking, FloatArray]
    image_wh: tuple[int, int]


def oracle_input(
    frame_id: str, annotation: Mapping[str, Any], image_wh: tuple[int, int], use_lines: bool
) -> FrameInput:
    """Oracle mode: the annotation-derived keypoints (confidence 1) and, with ``use_lines``, the annotated
    line and conic points (after the same relabellings as the keypoints)."""
    from pitchcal.annotations import derive

    d = derive(annotation, image_wh[0], image_wh[1])
    kp = np.column_stack([d.keypoints, np.where(np.isfinite(d.keypoints[:, 0]), 1.0, np.nan)])
    lines = dict(d.line_points) if use_lines else {}
    conics = dict(d.conic_points) if use_lines else {}
    return FrameInput(frame_id, kp, lines, conics, image_wh)


def keypoint_record_input(
    record: Mapping[str, Any], image_wh: tuple[int, int], use_lines: bool
) -> FrameInput:
    """A record of the keypoints JSONL (``id``, ``keypoints`` 57 x [x, y] | null, ``lines`` 23 x segment |
    null, optional ``confidence`` 57 floats) -> engine input. Malformed records raise ``ValueError``."""
    frame_id = str(record["id"])
    raw = record["keypoints"]
    if not isinstance(raw, list) or len(raw) != NUM_KEYPOINTS:
        raise ValueError(f"'keypoints' must be a list of {NUM_KEYPOINTS} entries")
    kp = np.full((NUM_KEYPOINTS, 3), np.nan)
    for i, p in enumerate(raw):
        if p is not None:
            kp[i, :2] = np.asarray(p, dtype=np.float64).reshape(2)
    conf = record.get("confidence")
    if conf is None:
        kp[:, 2] = np.where(np.isfinite(kp[:, 0]), 1.0, np.nan)
    else:
        c = np.array([np.nan if v is None else v for v in conf], dtype=np.float64)
        if c.shape != (NUM_KEYPOINTS,):
            raise ValueError(f"'confidence' must have {NUM_KEYPOINTS} values")
        kp[:, 2] = c
    lines: dict[Marking, FloatArray] = {}
    if use_lines and record.get("lines") is not None:
        segs = record["lines"]
        if len(segs) != len(LINE_MODEL_CLASSES):
            raise ValueError(f"'lines' must have {len(LINE_MODEL_CLASSES)} entries")
        for m, s in zip(LINE_MODEL_CLASSES, segs, strict=True):
            if s is not None:
                lines[m] = np.asarray(s, dtype=np.float64).reshape(2, 2)
    return FrameInput(frame_id, kp, lines, {}, image_wh)


@dataclass
class FrameOutcome:
    """The per-frame record of a batch run (JSON-serialisable through :meth:`to_record`)."""

    frame_id: str
    found: bool
    reason: str | None
    algorithm: str = ""
    rmse: float | None = None
    confidence: float = 0.0
    calibrate_ms: float = 0.0
    calibrate_cpu_ms: float = 0.0
    total_ms: float = 0.0
    total_cpu_ms: float = 0.0
    error: str | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def to_record(self) -> dict[str, Any]:
        return asdict(self)


def write_camera(out_dir: Path, frame_id: str, result: CalibrationResult) -> None:
    """``camera_<id>.json`` (atomic) with the extra keys ``homography`` (ground -> px) and ``confidence``."""
    assert result.camera is not None
    cam = result.camera
    h = cam.homography()
    cam.to_json(out_dir / f"camera_{frame_id}.json", homography=h.tolist(), confidence=result.confidence)


def calibrate_input(
    inp: FrameInput, config: SolverConfig, perturbation: Perturbation
) -> tuple[CalibrationResult, float, float]:
    """Perturb (when asked) and calibrate one frame.

    Returns:
        The result, the calibration's wall time and its CPU time of this process (s; the CPU time is the
        "one core" figure on a shared machine).
    """
    kp, lines, conics = inp.keypoints, inp.lines, inp.conics
    if perturbation.active:
        rng = perturbation.rng(inp.frame_id)
        kp, marks = perturb(kp, {**lines, **conics}, inp.image_wh, perturbation, rng)
        lines = {m: p for m, p in marks.items() if not m.is_conic}
        conics = {m: p for m, p in marks.items() if m.is_conic}
    t, c = time.perf_counter(), time.process_time()
    result = calibrate(kp, lines or None, conics or None, inp.image_wh, config)
    return result, time.perf_counter() - t, time.process_time() - c


def run_frame_safely(
    frame_id: str,
    make_input: Callable[[], FrameInput],
    config: SolverConfig,
    perturbation: Perturbation,
    out_dir: Path | None,
) -> tuple[FrameOutcome, CalibrationResult | None]:
    """One frame of a batch: build the input, calibrate, write the camera. Never raises.

    A ``ValueError`` while building the input (an unreadable annotation, a malformed record) is
    INVALID_INPUT; any other exception is UNEXPECTED, both with the exception type and message.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    if out_dir is not None:  # a camera of an earlier run into this folder must not outlive this frame's result
        (out_dir / f"camera_{frame_id}.json").unlink(missing_ok=True)
    try:
        inp = make_input()
    except ValueError as exc:  # AnnotationError, CameraFormatError and malformed records are ValueErrors
        return _error_outcome(frame_id, FailReason.INVALID_INPUT, exc, t0), None
    except Exception as exc:  # noqa: BLE001 - the batch's per-frame boundary (see module docstring)
        return _error_outcome(frame_id, FailReason.UNEXPECTED, exc, t0), None
    try:
        result, dt, dc = calibrate_input(inp, config, perturbation)
        if result and out_dir is not None:
            write_camera(out_dir, frame_id, result)
    except Exception as exc:  # noqa: BLE001 - the batch's per-frame boundary (see module docstring)
        if is_disk_error(exc):  # a full or read-only disk ends the batch, not this frame
            raise
        log.warning("frame %s: unexpected %s: %s", frame_id, type(exc).__name__, exc)
        return _error_outcome(frame_id, FailReason.UNEXPECTED, exc, t0), None
    outcome = FrameOutcome(
        frame_id=frame_id,
        found=bool(result),
        reason=None if result.reason is None else result.reason.value,
        algorithm=result.algorithm,
        rmse=float(result.rmse) if np.isfinite(result.rmse) else None,
        confidence=float(result.confidence),
        calibrate_ms=1e3 * dt,
        calibrate_cpu_ms=1e3 * dc,
        total_ms=1e3 * (time.perf_counter() - t0),
        total_cpu_ms=1e3 * (time.process_time() - c0),
        diagnostics=_jsonable(result.diagnostics),
    )
    return outcome, result


def _error_outcome(frame_id: str, reason: FailReason, exc: Exception, t0: float) -> FrameOutcome:
    return FrameOutcome(
        frame_id=frame_id,
        found=False,
        reason=reason.value,
        error=f"{type(exc).__name__}: {exc}",
        total_ms=1e3 * (time.perf_counter() - t0),
    )


def _jsonable(d: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _stats_ms(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p99": None, "mean": None}
    v = np.asarray(values)
    return {"median": float(np.median(v)), "p99": float(np.percentile(v, 99)), "mean": float(v.mean())}


def summarise(outcomes: Sequence[FrameOutcome], options: Mapping[str, Any]) -> dict[str, Any]:
    """``summary.json``: found / not found by reason, per-frame times (median, p99), the options."""
    not_found: dict[str, int] = {}
    algorithms: dict[str, int] = {}
    for o in outcomes:
        if o.found:
            algorithms[o.algorithm] = algorithms.get(o.algorithm, 0) + 1
        else:
            key = o.reason or FailReason.UNEXPECTED.value
            not_found[key] = not_found.get(key, 0) + 1
    computed = [o for o in outcomes if o.error is None]
    return {
        "frames": len(outcomes),
        "found": sum(o.found for o in outcomes),
        "not_found": dict(sorted(not_found.items())),
        "algorithms": dict(sorted(algorithms.items())),
        "ms_per_frame": {
            "calibrate": _stats_ms([o.calibrate_ms for o in computed]),
            "calibrate_cpu": _stats_ms([o.calibrate_cpu_ms for o in computed]),
            "total": _stats_ms([o.total_ms for o in outcomes]),
            "total_cpu": _stats_ms([o.total_cpu_ms for o in outcomes]),
        },
        "errors": [{"id": o.frame_id, "reason": o.reason, "error": o.error} for o in outcomes if o.error],
        "options": dict(options),
    }


def write_summary(out_dir: Path, summary: Mapping[str, Any], outcomes: Sequence[FrameOutcome] = ()) -> None:
    """``summary.json`` and, per frame, ``frames.jsonl`` (found, reason, algorithm, rmse, confidence, times)."""
    atomic_write(out_dir / "summary.json", json.dumps(summary, indent=2))
    if outcomes:
        atomic_write(
            out_dir / "frames.jsonl", "".join(json.dumps(o.to_record()) + "\n" for o in outcomes)
        )


@dataclass(frozen=True)
class OracleTask:
    """One frame of ``calibrate-annotations`` (picklable, for ``--workers``)."""

    path: Path
    image_wh: tuple[int, int]
    use_lines: bool
    config: SolverConfig
    perturbation: Perturbation
    out_dir: Path | None


def run_oracle_task(task: OracleTask) -> FrameOutcome:
    """Load an annotation, derive its keypoints (oracle), calibrate and write the camera. Never raises."""
    from pitchcal.annotations import load_annotation

    frame_id = task.path.stem

    def make() -> FrameInput:
        return oracle_input(frame_id, load_annotation(task.path), task.image_wh, task.use_lines)

    outcome, _ = run_frame_safely(frame_id, make, task.config, task.perturbation, task.out_dir)
    return outcome


@dataclass(frozen=True)
class KeypointTask:
    """One record of ``calibrate-keypoints`` (picklable): its line's JSON value (None: the line is not JSON)."""

    record: Any
    line_no: int
    image_wh: tuple[int, int]
    use_lines: bool
    config: SolverConfig
    out_dir: Path | None


def keypoint_tasks(
    path: Path, image_wh: tuple[int, int], use_lines: bool, config: SolverConfig, out_dir: Path | None
) -> list[KeypointTask]:
    """One task per non-blank line of a keypoints JSONL (:func:`pitchcal._io.iter_jsonl`); a line that is not a
    record becomes a task that fails with its reason, so a bad record never stops the run.

    Raises:
        OSError: the file cannot be read.
    """
    return [KeypointTask(rec, n, image_wh, use_lines, config, out_dir) for n, rec, _why in iter_jsonl(path)]


def run_keypoint_task(task: KeypointTask) -> FrameOutcome:
    """Calibrate one JSONL record and write the camera. Never raises."""
    record = task.record
    frame_id = str(record["id"]) if isinstance(record, dict) and "id" in record else f"line{task.line_no}"

    def make() -> FrameInput:
        if not isinstance(record, dict):
            raise ValueError("not a JSON object")
        try:
            return keypoint_record_input(record, task.image_wh, task.use_lines)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed record: {type(exc).__name__}: {exc}") from exc

    outcome, _ = run_frame_safely(frame_id, make, task.config, Perturbation(), task.out_dir)
    return outcome


def oracle_score(frames: Sequence[tuple[Mapping[str, Any], FrameInput]], config: SolverConfig) -> float:
    """Score (completeness x Acc@5, the SoccerNet metric) of ``config`` on (annotation, input) pairs."""
    from pitchcal.evaluate import evaluate_camera

    total = 0.0
    for annotation, inp in frames:
        result, _, _ = calibrate_input(inp, config, Perturbation())
        if result.camera is not None:
            total += float(
                evaluate_camera(result.camera, annotation, inp.image_wh, thresholds=(5,)).accuracy[0]
            )
    return total / max(len(frames), 1)
