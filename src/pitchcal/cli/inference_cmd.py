"""``pitchcal calibrate`` (images -> cameras with the models) and ``pitchcal submit`` (the 2023 challenge zip)."""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import typer

from pitchcal._io import atomic_path, atomic_write, is_disk_error, open_append
from pitchcal.cli.app import app, fail, hold_output, parse_wh, write_png
from pitchcal.run import EngineError

log = logging.getLogger(__name__)

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")
RESULTS_NAME = "results.jsonl"


def collect_inputs(inputs: list[Path]) -> dict[str, Path]:
    """Image files and folders -> id (file stem) -> path.

    A folder contributes the images at its top level; when it holds none but exactly one subfolder with images
    (a SoccerNet split folder such as ``DATA/valid``), that subfolder's. An explicit file is taken whatever its
    extension (a non-image is then reported per item). Two inputs with the same id are an error; a folder without
    images is a warning when other inputs have some.
    """
    out: dict[str, Path] = {}
    empty: list[Path] = []

    def add(p: Path) -> None:
        if p.stem in out and out[p.stem] != p:
            raise typer.BadParameter(f"two inputs have the id {p.stem!r}: {out[p.stem]} and {p}")
        out[p.stem] = p

    for item in inputs:
        if item.is_dir():
            imgs = sorted(f for f in item.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_EXTENSIONS)
            if not imgs:
                subs = [
                    d for d in sorted(item.iterdir())
                    if d.is_dir() and any(f.suffix.lower() in IMAGE_EXTENSIONS for f in d.iterdir())
                ]  # fmt: skip
                if len(subs) == 1:
                    imgs = sorted(f for f in subs[0].iterdir() if f.suffix.lower() in IMAGE_EXTENSIONS)
            if not imgs:
                empty.append(item)
            for f in imgs:
                add(f)
        elif item.exists():
            add(item)
        else:
            raise typer.BadParameter(f"no such file or folder: {item}")
    if out:  # with no image at all the caller ends the command with one error line
        for item in empty:
            typer.echo(f"warning: no images in {item}", err=True)
    return out


RETRIED_REASONS = ("UNEXPECTED", "WRITE_FAILED", "UNREADABLE_IMAGE")
"""Failures a resumed run tries again (a bug, a full disk, a file being copied); calibration failures stay."""


def run_key(calibrator: Any, size: tuple[int, int] | None) -> str:
    """What a result depends on: the weights' bytes, the Calibrator's settings, the output size and the version.

    A resumed run reuses only results with the same run key, so new weights or settings in the same --out
    recompute every image instead of mixing two models' cameras."""
    import hashlib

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


def _read_records(out: Path) -> list[dict[str, Any]]:
    """The records of ``out``'s results.jsonl, in order (none when there is no file; a line cut by an
    interruption is passed over)."""
    path = out / RESULTS_NAME
    if not path.exists():
        return []
    records = []
    for line in path.read_text(errors="replace").splitlines():  # a corrupt byte spoils its line only
        try:
            rec = json.loads(line)
            rec["id"] = str(rec["id"])
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
        records.append(rec)
    return records


def _done_records(records: list[dict[str, Any]], out: Path, key: str | None = None) -> dict[str, dict[str, Any]]:
    """Of an earlier run's records, those with this run ``key`` (any, when None): ids with a camera whose file
    exists, or with a recorded calibration failure (not one of :data:`RETRIED_REASONS`). The last record of an id
    wins."""
    done: dict[str, dict[str, Any]] = {}
    for rec in records:
        fid = rec["id"]
        if key is not None and rec.get("run_key", rec.get("signature")) != key:  # "signature": before 2026-12
            continue
        if rec.get("found") and not (out / f"camera_{fid}.json").exists():
            continue
        if not rec.get("found") and str(rec.get("reason") or "").startswith(RETRIED_REASONS):
            done.pop(fid, None)
            continue
        done[fid] = rec
    return done


def _load_done(out: Path, key: str | None = None) -> dict[str, dict[str, Any]]:
    """:func:`_done_records` of ``out``'s results.jsonl."""
    return _done_records(_read_records(out), out, key)


def run_calibrate(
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

    The local run is a pipeline (:func:`calibrate_chunks`: two batches in flight, ``workers`` > 1 calibration
    processes; None: 1); ``engine="ray"`` runs one task per batch on Ray workers (``workers`` of them, None: one per
    CPU of the cluster; ``address`` None: a local Ray). The files written are the same either way (only the
    ``timings`` of results.jsonl differ)."""
    from pitchcal.draw import Minimap
    from pitchcal.run import rate_progress

    out.mkdir(parents=True, exist_ok=True)
    this_run = run_key(calibrator, size)
    done = _resumable(out, this_run, inputs, overlay, keypoints_out, quiet)
    todo = [(fid, p) for fid, p in inputs.items() if fid not in done]
    writer = _ResultWriter(out, this_run, size, Minimap() if overlay else None, keypoints_out is not None)
    t0 = time.perf_counter()
    n_new = 0
    with rate_progress("calibrate", "frames", quiet) as tick, open_append(out / RESULTS_NAME) as results:
        tick(0, len(todo))
        chunks = [todo[k : k + batch] for k in range(0, len(todo), batch)]
        if engine == "ray":
            from pitchcal.run import ray_map

            setup = functools.partial(_build_calibrator, calibrator_spec(calibrator))
            produced = ray_map(_calibrate_chunk, chunks, setup, workers=workers, address=address)
        else:
            produced = calibrate_chunks(calibrator, chunks, workers or 1)
        for chunk, res in zip(chunks, produced, strict=True):
            for (fid, path), r in zip(chunk, res, strict=True):
                rec = writer.write(fid, path, r)
                results.write(json.dumps(rec) + "\n")
                done[fid] = rec
                n_new += 1
            results.flush()
            tick(n_new, len(todo))
    recs = [done[fid] for fid in inputs if fid in done]
    summary = _summary(recs, len(inputs), n_new, time.perf_counter() - t0, size, this_run, calibrator)
    atomic_write(out / "summary.json", json.dumps(summary, indent=2))
    if keypoints_out is not None:
        kp_lines = [
            {"id": r["id"], "keypoints": r["keypoints"], "confidence": r["confidence_kp"]}
            if "keypoints" in r
            else {"id": r["id"], "error": r.get("reason") or "no keypoints"}
            for r in recs
        ]
        atomic_write(keypoints_out, "".join(json.dumps(k) + "\n" for k in kp_lines))
    return summary


def _resumable(
    out: Path,
    this_run: str,
    inputs: dict[str, Path],
    overlay: bool,
    keypoints_out: Path | None,
    quiet: bool,
) -> dict[str, dict[str, Any]]:
    """The earlier results in ``out`` this run can keep: the same run key, the overlays when ``overlay`` asks for
    them, the keypoints when ``keypoints_out`` does. The others are computed again (said once on stderr)."""
    records = _read_records(out)  # read once: this run's records, and all of them for the stale count
    done = _done_records(records, out, this_run)
    if overlay:  # a camera of a run without --overlay gets its pictures now
        done = {k: r for k, r in done.items() if not r.get("found") or (out / f"{k}_overlay.png").exists()}
    if keypoints_out is not None:  # results of a run without --keypoints-out lack the points
        done = {k: r for k, r in done.items() if "keypoints" in r or r.get("image_wh") is None}
    stale = [fid for fid in _done_records(records, out) if fid in inputs and fid not in done]
    if stale and not quiet:
        typer.echo(
            f"note: {len(stale)} earlier result(s) in {out} came from other weights or settings; "
            "computing them again",
            err=True,
        )
    return done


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

    def write(self, fid: str, path: Path, r: Any) -> dict[str, Any]:
        import cv2

        out = self.out
        rec: dict[str, Any] = {"id": fid, "run_key": self.this_run, "input": str(path),
                               "found": r.camera is not None,
                               "reason": r.reason, "confidence": round(float(r.confidence), 4),
                               "image_wh": list(r.image_wh) if r.image_wh else None,
                               "timings": {k2: round(v, 5) for k2, v in r.timings.items()}}  # fmt: skip
        if r.image_refinement is not None:
            rec["image_refinement"] = r.image_refinement
        if self.with_keypoints and r.keypoints is not None and r.image_wh is not None:
            rec.update(_keypoint_fields(r.keypoints, r.image_wh, self.size))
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

    def _pictures(self, fid: str, path: Path, r: Any) -> None:
        from pitchcal.draw import draw_caption, draw_pitch_overlay
        from pitchcal.inference import load_image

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


def _calibrate_chunk(calibrator: Any, chunk: list[tuple[str, Path]], solve_pool: Any = None) -> list[Any]:
    """One model batch of (id, path) -> its ImageResults; an unexpected failure is every image's result."""
    ids = [fid for fid, _ in chunk]
    try:
        return list(calibrator.calibrate_batch([p for _, p in chunk], ids=ids, solve_pool=solve_pool))
    except Exception as e:  # noqa: BLE001 - the batch boundary: record and go on
        log.exception("batch %s failed", ids)
        from pitchcal.inference import ImageResult

        return [ImageResult(fid, None, reason=f"UNEXPECTED: {type(e).__name__}: {e}") for fid in ids]


def calibrate_chunks(calibrator: Any, chunks: list[list[tuple[str, Path]]], workers: int = 1) -> Iterator[list[Any]]:
    """The ImageResults of each chunk (one model batch of (id, path)), in order.

    A pipeline (:func:`pitchcal.run.ordered_map`): ``workers`` 1, two chunks in flight in two threads of this
    process, so one chunk's decoding and model pass overlap the other's calibration (the model passes take turns);
    more, the next chunks' images are decoded and resized while the model runs on one chunk and ``workers``
    processes (:class:`pitchcal.run.SolvePool`) calibrate the images of the chunks before. The results are those
    of one chunk after the other."""
    from pitchcal.run import SolvePool, ordered_map, pipeline_threads

    size = max((len(c) for c in chunks), default=1)
    threads = pipeline_threads(workers, size)
    with SolvePool(calibrator, workers) if workers > 1 else contextlib.nullcontext() as pool:
        yield from ordered_map(functools.partial(_calibrate_chunk, calibrator, solve_pool=pool), chunks, threads)


CALIBRATOR_SETTINGS = ("weights_keypoints", "weights_lines", "solver", "input_wh", "min_keypoint_confidence",
                       "min_line_confidence", "use_lines", "lines_below", "flip_test", "refine_image",
                       "min_confidence", "backend", "batch_size", "precision")  # fmt: skip
"""The Calibrator's arguments that are also its attributes: what rebuilds it elsewhere (a Ray worker)."""
RESULT_SETTINGS = tuple(k for k in CALIBRATOR_SETTINGS if k not in ("weights_keypoints", "weights_lines", "batch_size"))
"""Those a result depends on besides the weights' bytes (the model-batch size does not): the run key's."""


def calibrator_spec(calibrator: Any) -> dict[str, Any]:
    """The keyword arguments that build the same Calibrator elsewhere (a Ray worker): weights and settings."""
    spec = {k: getattr(calibrator, k) for k in CALIBRATOR_SETTINGS if hasattr(calibrator, k)}
    spec["device"] = str(getattr(calibrator, "device", "cpu"))
    return spec


def _build_calibrator(spec: dict[str, Any]) -> Any:
    from pitchcal.inference import Calibrator

    return Calibrator(**spec)


def _keypoint_fields(kp: Any, image_wh: tuple[int, int], size: tuple[int, int] | None) -> dict[str, Any]:
    """(57, 3) detected keypoints in image pixels -> ``keypoints`` (57 x [x, y] or null, in the pixels of the
    written cameras) and ``confidence_kp`` (57 peak confidences, 0 for points below the detection threshold)."""
    import numpy as np

    pts = np.asarray(kp, dtype=np.float64)
    sx, sy = (1.0, 1.0) if size is None else (size[0] / image_wh[0], size[1] / image_wh[1])
    xy: list[list[float] | None] = []
    conf: list[float] = []
    for x, y, c in pts:
        ok = bool(np.isfinite(x) and np.isfinite(y))
        xy.append([round(float(x) * sx, 3) + 0.0, round(float(y) * sy, 3) + 0.0] if ok else None)
        conf.append(round(float(c), 4) if ok and np.isfinite(c) else 0.0)
    return {"keypoints": xy, "confidence_kp": conf}


FLIP_TEST_HELP = "Average the models' output with the mirrored image's (2x model time, more accurate)."
BACKEND_HELP = (
    "Model runtime: torch, onnx (ONNX Runtime, CPU; needs pitchcal[onnx]) or auto (onnx on the CPU when "
    "installed, else torch)."
)
BATCH_HELP = "Images per model batch (32-128 on a GPU)."
WORKERS_HELP = (
    "Local: calibration workers, with image decoding and the model of the next batches overlapping them "
    "(default 1: calibration in a thread of this process; more: processes; the same files either way). "
    "Ray: workers (default: one per CPU)."
)
ENGINE_HELP = "local (this process) or ray (one task per batch on Ray workers; needs pitchcal[ray])."
ADDRESS_HELP = "The Ray cluster (ray://HOST:10001 or HOST:6379; default: start a local Ray on this machine)."
MIN_CONFIDENCE_HELP = "Write no camera whose confidence is below this (reported as LOW_CONFIDENCE)."
REFINE_IMAGE_HELP = (
    "Refine each camera against the image's own marking pixels (kept only when the alignment improves and the "
    "keypoints still agree; before/after alignment in results.jsonl)."
)


def check_engine(engine: str, address: str | None) -> None:
    """A bad ``--engine``, ``--address`` without Ray, or Ray not installed: one ``error:`` line, exit 2."""
    from pitchcal.run import ENGINES, require_ray

    if engine not in ENGINES:
        fail(f"--engine {engine}: expected one of {', '.join(ENGINES)}")
    if address and engine != "ray":
        fail("--address is the Ray cluster's: it needs --engine ray")
    if engine == "ray":
        try:
            require_ray()
        except EngineError as e:
            fail(str(e))


def _calibrator(
    weights_keypoints: Path | None,
    weights_lines: Path | None,
    device: str,
    flip_test: bool = True,
    refine_image: bool = True,
    min_confidence: float = 0.0,
    backend: str = "auto",
    batch_size: int | None = None,
    use_lines: bool = True,
) -> Any:
    try:
        from pitchcal.inference import Calibrator, WeightsError
    except ImportError as e:
        typer.echo(
            f"error: the models need torch and safetensors (pip install pitchcal[models]): {e}", err=True
        )
        raise typer.Exit(1) from None
    try:
        return Calibrator(
            weights_keypoints=weights_keypoints,
            weights_lines=weights_lines,
            device=device,
            flip_test=flip_test,
            refine_image=refine_image,
            min_confidence=min_confidence,
            backend=backend,
            batch_size=batch_size,
            use_lines=use_lines,
        )
    except WeightsError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(1) from None
    except ValueError as e:  # a bad --backend
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None


@app.command("calibrate")
def calibrate_cmd(
    inputs: list[Path] = typer.Argument(
        ..., help="Image files and/or folders (images at a folder's top level)."
    ),
    out: Path = typer.Option(..., "--out", help="Output folder (camera_<id>.json, overlays, summary.json)."),
    weights_keypoints: Path | None = typer.Option(
        None, "--weights-keypoints", help="Keypoint model safetensors (default: the embedded model)."
    ),
    weights_lines: Path | None = typer.Option(
        None,
        "--weights-lines",
        help="A separate line model's safetensors (default: the keypoint model's own line head when it has one).",
    ),
    lines: bool = typer.Option(
        True,
        "--lines/--no-lines",
        help="Use the detected lines as a second opinion where the image doubts the keypoint camera "
        "(--no-lines: the keypoint-only path).",
    ),
    batch: int = typer.Option(4, "--batch", "--batch-size", min=1, help=BATCH_HELP),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda (fp16 on CUDA)."),
    size: str | None = typer.Option(
        None,
        "--size",
        help="WxH of the written cameras' pixels (default: each input's own; 960x540 for SoccerNet).",
    ),
    overlay: bool = typer.Option(
        False, "--overlay", help="Also write <id>_overlay.png and <id>_minimap.png."
    ),
    list_results: bool = typer.Option(False, "--list", help="Print one line per image (camera or reason)."),
    flip_test: bool = typer.Option(True, "--flip-test/--no-flip-test", help=FLIP_TEST_HELP),
    refine_image: bool = typer.Option(True, "--refine-image/--no-refine-image", help=REFINE_IMAGE_HELP),
    min_confidence: float = typer.Option(0.0, "--min-confidence", min=0.0, max=1.0, help=MIN_CONFIDENCE_HELP),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP),
    keypoints_out: Path | None = typer.Option(
        None,
        "--keypoints-out",
        help="Also write the detected keypoints with their confidences to this JSONL (the input of "
        "`pitchcal evaluate-keypoints`), in the pixels of the written cameras.",
    ),
    workers: int | None = typer.Option(None, "--workers", min=1, help=WORKERS_HELP),
    engine: str = typer.Option("local", "--engine", help=ENGINE_HELP),
    address: str | None = typer.Option(None, "--address", help=ADDRESS_HELP),
) -> None:
    """Calibrate images with the keypoint (+ line) model: one camera_<id>.json per image with a camera.

    Resumable: ids already in results.jsonl from the same weights and settings (with a camera or a recorded
    calibration failure) are skipped; other weights or settings recompute them, and unreadable images, write
    failures, unexpected errors and (with --overlay) cameras without pictures are done again. A bad image is
    reported in summary.json and never stops the batch.
    """
    wh = parse_wh(size)
    items = collect_inputs(inputs)
    if not items:
        fail(f"no images in {', '.join(map(str, inputs))} (expected image files or folders of images)")
    check_engine(engine, address)
    hold_output(out)
    cal = _calibrator(weights_keypoints, weights_lines, device, flip_test, refine_image, min_confidence, backend,
                      batch_size=batch, use_lines=lines)  # fmt: skip
    try:
        s = run_calibrate(items, out, cal, batch=batch, size=wh, overlay=overlay, keypoints_out=keypoints_out,
                          workers=workers, engine=engine, address=address)  # fmt: skip
    except EngineError as e:
        fail(str(e))
    if list_results:
        for rec in _load_done(out, s["run_key"]).values():
            if rec["id"] not in items:
                continue
            if rec.get("found"):
                extra = f", rmse {rec['rmse_px']:.2f} px" if rec.get("rmse_px") is not None else ""
                typer.echo(f"{rec['id']}: camera, confidence {rec['confidence']:.2f}{extra}")
            else:
                typer.echo(f"{rec['id']}: no camera ({rec.get('reason')})")
    fps = s["frames_per_second"]
    typer.echo(
        f"{s['found']} of {s['inputs']} images calibrated ({s['resumed']} from an earlier run)"
        + (f", {fps:.2f} frames/s" if fps else "")
        + (f"; not found: {s['reasons']}" if s["reasons"] else "")
    )


@app.command("submit")
def submit_cmd(
    images: Path = typer.Option(..., "--images", help="Folder of challenge images (e.g. the test split)."),
    out: Path = typer.Option(..., "--out", help="The submission zip (camera_<id>.json at its root)."),
    work: Path | None = typer.Option(
        None, "--work", help="Folder for the cameras (resumable); default: <out without .zip>_cameras."
    ),
    weights_keypoints: Path | None = typer.Option(
        None, "--weights-keypoints", help="Keypoint model safetensors."
    ),
    weights_lines: Path | None = typer.Option(None, "--weights-lines", help="Line model safetensors."),
    batch: int = typer.Option(4, "--batch", "--batch-size", min=1, help=BATCH_HELP),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda."),
    flip_test: bool = typer.Option(True, "--flip-test/--no-flip-test", help=FLIP_TEST_HELP),
    refine_image: bool = typer.Option(True, "--refine-image/--no-refine-image", help=REFINE_IMAGE_HELP),
    min_confidence: float = typer.Option(0.0, "--min-confidence", min=0.0, max=1.0, help=MIN_CONFIDENCE_HELP),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP),
) -> None:
    """The SoccerNet 2023 camera-calibration submission: cameras at 960x540, zipped flat."""
    if not images.is_dir():
        fail(f"--images {images}: no such folder (expected a folder of challenge images)")
    items = collect_inputs([images])
    if not items:
        fail(f"--images {images}: no images in this folder; no submission written")
    work_dir = work or out.with_name(out.stem + "_cameras")
    hold_output(work_dir)
    cal = _calibrator(weights_keypoints, weights_lines, device, flip_test, refine_image, min_confidence, backend)
    s = run_calibrate(items, work_dir, cal, batch=batch, size=(960, 540))
    out.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for fid in items:
            cam = work_dir / f"camera_{fid}.json"
            if cam.exists():
                z.write(cam, arcname=cam.name)
                n += 1
    typer.echo(f"wrote {out}: {n} cameras for {s['inputs']} images ({s['not_found']} without a camera)")
