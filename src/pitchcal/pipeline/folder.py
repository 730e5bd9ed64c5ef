"""Folders of images -> an output folder of cameras: what ``pitchcal calibrate`` and ``pitchcal submit`` run.

:func:`calibrate_folder` writes ``camera_<id>.json`` per image with a camera (SoccerNet camera JSON plus its
homography and confidence), one results.jsonl record per image (camera or reason, timings, the run key), optional
overlay and minimap pictures, and summary.json. It resumes: ids already done under the same run key
(:mod:`pitchcal.pipeline.runs`) are kept. A bad image is a record with its reason, never the end of the batch.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import sys
import time
from collections.abc import Callable, Generator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pitchcal._io import append_jsonl, atomic_write, is_disk_error, open_append
from pitchcal.pipeline.images import load_image, write_png
from pitchcal.pipeline.result import ImageResult
from pitchcal.pipeline.runs import (
    RESULTS_NAME,
    build_calibrator,
    calibrator_spec,
    resumable,
    run_key,
    take_over,
)

if TYPE_CHECKING:
    from pitchcal.run import StagedRun

log = logging.getLogger(__name__)

__all__ = ["IMAGE_EXTENSIONS", "InputError", "calibrate_chunks", "calibrate_folder", "collect_inputs"]

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")


class InputError(ValueError):
    """The inputs named cannot be taken (a missing path, two images with one id)."""


def _folder_images(item: Path) -> list[Path]:
    """A folder's top-level images; with none, those of its only subfolder with images (``DATA/valid``)."""
    imgs = sorted(f for f in item.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS)
    if not imgs:
        subs = [d for d in sorted(item.iterdir())
                if d.is_dir() and any(f.suffix.lower() in IMAGE_EXTENSIONS for f in d.iterdir())]  # fmt: skip
        if len(subs) == 1:
            imgs = sorted(f for f in subs[0].iterdir() if f.suffix.lower() in IMAGE_EXTENSIONS)
    return imgs


def collect_inputs(inputs: list[Path], warn: Callable[[str], None] | None = None) -> dict[str, Path]:
    """Image files and folders -> id (file stem) -> path.

    A folder contributes the images at its top level; when it holds none but exactly one subfolder with images
    (a SoccerNet split folder such as ``DATA/valid``), that subfolder's. An explicit file is taken whatever its
    extension (a non-image is then reported per item). A folder without images is told to ``warn`` when other
    inputs have some.

    Raises:
        InputError: a path does not exist, or two inputs have the same id.
    """
    out: dict[str, Path] = {}
    empty: list[Path] = []

    def add(p: Path) -> None:
        if p.stem in out and out[p.stem] != p:
            raise InputError(f"two inputs have the id {p.stem!r}: {out[p.stem]} and {p}")
        out[p.stem] = p

    for item in inputs:
        if item.is_dir():
            imgs = _folder_images(item)
            if not imgs:
                empty.append(item)
            for f in imgs:
                add(f)
        elif item.exists():
            add(item)
        else:
            raise InputError(f"no such file or folder: {item}")
    if out and warn is not None:  # with no image at all the caller ends the command with one error line
        for item in empty:
            warn(f"warning: no images in {item}")
    return out


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr)


def calibrate_folder(
    inputs: dict[str, Path],
    out: Path,
    calibrator: Any,
    batch: int = 4,
    size: tuple[int, int] | None = None,
    overlay: bool = False,
    quiet: bool = False,
    keypoints_out: Path | None = None,
    workers: int | None = None,
    engine: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Calibrate every input into ``out`` (resumable), returning the summary that is also written.

    With ``keypoints_out``, each image's detected keypoints (and their confidences) are kept in its
    results.jsonl record and written to that JSONL file in the ``pitchcal keypoints`` schema plus
    ``"confidence"`` (the input of ``pitchcal evaluate-keypoints`` and ``calibrate-keypoints``), in the pixels
    of the written cameras; an earlier result without them is computed again.

    The local run is a pipeline (:func:`calibrate_chunks`: batches in flight, ``workers`` > 1 calibration
    processes; None: 1); ``engine="ray"`` runs one task per batch on Ray workers (``workers`` of them, None: one per
    CPU of the cluster; ``address`` None: a local Ray). The files written are the same either way (only the
    ``timings`` of results.jsonl differ).

    Raises:
        pitchcal.run.EngineError: the Ray engine cannot start.
    """
    from pitchcal.draw import Minimap
    from pitchcal.run import bound_heap, one_thread_per_call, rate_progress

    bound_heap()
    out.mkdir(parents=True, exist_ok=True)
    this_run = run_key(calibrator, size)
    done = resumable(out, this_run, inputs, overlay, keypoints_out is not None, None if quiet else _stderr)
    todo = [(fid, p) for fid, p in inputs.items() if fid not in done]
    writer = _ResultWriter(out, this_run.value, size, Minimap() if overlay else None, keypoints_out is not None)
    t0 = time.perf_counter()
    n_new = 0
    chunks = [todo[k : k + batch] for k in range(0, len(todo), batch)]
    produced: StagedRun | Generator[list[ImageResult], None, None]
    with one_thread_per_call(), contextlib.ExitStack() as stack:
        if engine == "ray":
            from pitchcal.run import ray_map

            setup = functools.partial(build_calibrator, calibrator_spec(calibrator))
            produced = ray_map(_calibrate_chunk, chunks, setup, workers=workers, address=address)
        else:  # the first model passes start here, beside the progress bar's imports and the first records
            produced = calibrate_chunks(calibrator, chunks, workers or 1)
        stack.enter_context(contextlib.closing(produced))  # a failed write stops the model passes in flight
        tick = stack.enter_context(rate_progress("calibrate", "frames", quiet))
        results = stack.enter_context(open_append(out / RESULTS_NAME))
        append_jsonl(results, take_over(done, this_run))  # an earlier pitchcal's records, under this run's key
        tick(0, len(todo))
        for chunk, res in zip(chunks, produced, strict=True):
            recs = [writer.write(fid, path, r) for (fid, path), r in zip(chunk, res, strict=True)]
            append_jsonl(results, recs)
            done.update((rec["id"], rec) for rec in recs)
            n_new += len(recs)
            tick(n_new, len(todo))
    recs = [done[fid] for fid in inputs if fid in done]
    summary = _summary(recs, len(inputs), n_new, time.perf_counter() - t0, size, this_run.value, calibrator)
    atomic_write(out / "summary.json", json.dumps(summary, indent=2))
    if keypoints_out is not None:
        _write_keypoints(keypoints_out, recs)
    return summary


def _write_keypoints(path: Path, recs: list[dict[str, Any]]) -> None:
    lines = [
        {"id": r["id"], "keypoints": r["keypoints"], "confidence": r["confidence_kp"]}
        if "keypoints" in r
        else {"id": r["id"], "error": r.get("reason") or "no keypoints"}
        for r in recs
    ]
    atomic_write(path, "".join(json.dumps(k) + "\n" for k in lines))


class _ResultWriter:
    """One image's result -> its results.jsonl record and files: ``camera_<id>.json`` (at ``size``), the overlay
    and minimap pictures with ``minimap``; a result without a camera removes an earlier run's files of that image,
    and a failed write turns the record into ``WRITE_FAILED`` with no camera file left behind."""

    def __init__(
        self, out: Path, this_run: str, size: tuple[int, int] | None, minimap: Any, with_keypoints: bool
    ) -> None:
        self.out, self.this_run, self.size, self.minimap, self.with_keypoints = (
            out, this_run, size, minimap, with_keypoints
        )  # fmt: skip

    def write(self, fid: str, path: Path, r: ImageResult) -> dict[str, Any]:
        import cv2

        out = self.out
        rec: dict[str, Any] = {"id": fid, "run_key": self.this_run, "input": str(path),
                               "found": r.camera is not None,
                               "reason": r.reason, "confidence": round(float(r.confidence), 4),
                               "image_wh": list(r.image_wh) if r.image_wh else None, "mirrored": r.mirrored,
                               "timings": {k2: round(v, 5) for k2, v in r.timings.items()}}  # fmt: skip
        if r.image_refinement is not None:
            rec["image_refinement"] = r.image_refinement
        if self.with_keypoints and r.keypoints is not None and r.image_wh is not None:
            rec.update(keypoint_fields(r.keypoints, r.image_wh, self.size))
        try:
            if r.camera is None:  # no camera file of an earlier run may outlive this result
                for stale_file in (f"camera_{fid}.json", f"{fid}_overlay.png", f"{fid}_minimap.png"):
                    (out / stale_file).unlink(missing_ok=True)
                return rec
            cam = r.camera if self.size is None else r.camera.rescaled(self.size)
            if self.minimap is not None:
                self._pictures(fid, path, r)
            cam.to_json(out / f"camera_{fid}.json", homography=cam.homography().tolist(),
                        confidence=float(r.confidence))  # fmt: skip
            if r.calibration is not None:
                rec["rmse_px"] = round(float(r.calibration.rmse), 3)
                rec["algorithm"] = r.calibration.algorithm
        except (OSError, ValueError, cv2.error) as e:
            if is_disk_error(e):  # a full or read-only disk ends the run (exit 74), not one image
                raise
            rec.update(found=False, reason=f"WRITE_FAILED: {type(e).__name__}: {e}")
            (out / f"camera_{fid}.json").unlink(missing_ok=True)
        return rec

    def _pictures(self, fid: str, path: Path, r: ImageResult) -> None:
        from pitchcal.draw import draw_caption, draw_pitch_overlay

        assert r.camera is not None
        img = load_image(path)
        ov = draw_caption(draw_pitch_overlay(img, r.camera), f"{fid}  conf {r.confidence:.2f}")
        write_png(self.out / f"{fid}_overlay.png", ov)
        write_png(self.out / f"{fid}_minimap.png", self.minimap.draw(r.camera, caption=fid))


def _summary(
    recs: list[dict[str, Any]],
    n_inputs: int,
    n_new: int,
    seconds: float,
    size: tuple[int, int] | None,
    this_run: str,
    calibrator: Any,
) -> dict[str, Any]:
    """summary.json of a run: counts, reasons (their first word), speed of this run's new results, the run key."""
    reasons: dict[str, int] = {}
    for r in recs:
        if not r.get("found"):
            key = str(r.get("reason") or "UNKNOWN").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    return {
        "inputs": n_inputs,
        "found": sum(1 for r in recs if r.get("found")),
        "not_found": sum(1 for r in recs if not r.get("found")),
        "reasons": reasons,
        "processed_now": n_new,
        "resumed": n_inputs - n_new,
        "seconds": round(seconds, 3),
        "frames_per_second": round(n_new / seconds, 3) if seconds > 0 and n_new else None,
        "size": list(size) if size else None,
        "run_key": this_run,
        "weights_keypoints": str(getattr(calibrator, "weights_keypoints", "")),
        "weights_lines": str(getattr(calibrator, "weights_lines", "") or ""),
        "not_found_items": [{"id": r["id"], "reason": r.get("reason")} for r in recs if not r.get("found")],
    }


def _calibrate_chunk(calibrator: Any, chunk: list[tuple[str, Path]], solve_pool: Any = None) -> list[ImageResult]:
    """One model batch of (id, path) -> its ImageResults; an unexpected failure is every image's result."""
    ids = [fid for fid, _ in chunk]
    try:
        return list(calibrator.calibrate_batch([p for _, p in chunk], ids=ids, solve_pool=solve_pool))
    except Exception as e:  # noqa: BLE001 - the batch boundary: record and go on
        return _failed_chunk(ids, e)


def _failed_chunk(ids: list[str], e: Exception) -> list[ImageResult]:
    log.exception("batch %s failed", ids)
    return [ImageResult(fid, None, reason=f"UNEXPECTED: {type(e).__name__}: {e}") for fid in ids]


def _detect_chunk(calibrator: Any, chunk: list[tuple[str, Path]]) -> tuple[list[str], Any]:
    """The model half of :func:`_calibrate_chunk`: (ids, the chunk's :class:`~pitchcal.pipeline.calibrator.DetectedBatch`,
    or the exception that stopped it)."""
    ids = [fid for fid, _ in chunk]
    try:
        return ids, calibrator.detect_batch([p for _, p in chunk], ids=ids)
    except Exception as e:  # noqa: BLE001 - the batch boundary: recorded by the calibration half
        return ids, e


def _solve_chunk(calibrator: Any, detected: tuple[list[str], Any]) -> Any:
    """The calibration half of :func:`_calibrate_chunk`, as steps (:func:`pitchcal.run.staged_map`)."""
    ids, batch = detected
    if isinstance(batch, Exception):
        return _failed_chunk(ids, batch)
    try:
        return list((yield from calibrator.solve_steps(batch)))
    except Exception as e:  # noqa: BLE001 - the batch boundary: record and go on
        return _failed_chunk(ids, e)


def calibrate_chunks(
    calibrator: Any, chunks: list[list[tuple[str, Path]]], workers: int = 1
) -> StagedRun | Generator[list[ImageResult], None, None]:
    """The ImageResults of each chunk (one model batch of (id, path)), in order.

    ``workers`` 1: a pipeline of two halves (:func:`pitchcal.run.staged_map`): the next chunks are decoded and go
    through the model in one thread for each model pass the Detector runs at once, while this thread calibrates
    the chunk before; its first model passes start at once, before the first result is asked for. More: a
    pipeline of whole chunks (:func:`pitchcal.run.ordered_map`), the next chunks' images decoded and resized while
    the model runs on one chunk and ``workers`` processes (:class:`pitchcal.run.SolvePool`) calibrate the images of
    the chunks before. The results are those of one chunk after the other."""
    from pitchcal.run import staged_map

    passes = getattr(getattr(calibrator, "detector", None), "concurrent_passes", 1)  # any calibrate_batch will do
    if workers <= 1 and hasattr(calibrator, "detect_batch"):
        return staged_map(functools.partial(_detect_chunk, calibrator),
                          functools.partial(_solve_chunk, calibrator), chunks, passes, passes)  # fmt: skip
    return _whole_chunks(calibrator, chunks, workers, passes)


def _whole_chunks(
    calibrator: Any, chunks: list[list[tuple[str, Path]]], workers: int, passes: int
) -> Generator[list[ImageResult], None, None]:
    """:func:`calibrate_chunks` of whole chunks, each calibrated in the thread that ran its model pass."""
    from pitchcal.run import SolvePool, ordered_map, pipeline_threads

    size = max((len(c) for c in chunks), default=1)
    threads = pipeline_threads(workers, size, passes)
    with SolvePool(calibrator, workers) if workers > 1 else contextlib.nullcontext() as pool:
        yield from ordered_map(functools.partial(_calibrate_chunk, calibrator, solve_pool=pool), chunks, threads)


def keypoint_fields(kp: Any, image_wh: tuple[int, int], size: tuple[int, int] | None) -> dict[str, Any]:
    """(57, 3) detected keypoints in image pixels -> ``keypoints`` (57 x [x, y] or null, in the pixels of the
    written cameras) and ``confidence_kp`` (57 peak confidences, 0 for points below the detection threshold)."""
    pts = np.asarray(kp, dtype=np.float64)
    sx, sy = (1.0, 1.0) if size is None else (size[0] / image_wh[0], size[1] / image_wh[1])
    xy: list[list[float] | None] = []
    conf: list[float] = []
    for x, y, c in pts:
        ok = bool(np.isfinite(x) and np.isfinite(y))
        xy.append([round(float(x) * sx, 3) + 0.0, round(float(y) * sy, 3) + 0.0] if ok else None)
        conf.append(round(float(c), 4) if ok and np.isfinite(c) else 0.0)
    return {"keypoints": xy, "confidence_kp": conf}
