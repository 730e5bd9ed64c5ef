"""``pitchcal calibrate`` (images -> cameras with the models) and ``pitchcal submit`` (the 2023 challenge zip).

The work is :func:`pitchcal.pipeline.folder.calibrate_folder`; this module parses the options and prints."""

from __future__ import annotations

import zipfile
from pathlib import Path

import typer

from pitchcal._io import atomic_path
from pitchcal.cli.app import app, fail, hold_output, parse_wh
from pitchcal.cli.options import (
    ADDRESS_HELP,
    BACKEND_HELP,
    BATCH_HELP,
    DEVICE_HELP,
    ENGINE_HELP,
    FLIP_BELOW_HELP,
    FLIP_TEST_HELP,
    MIN_CONFIDENCE_HELP,
    PRECISION_HELP,
    REFINE_IMAGE_HELP,
    WEIGHTS_KEYPOINTS_HELP,
    WORKERS_HELP,
    build_calibrator,
    check_engine,
    folder_threads,
)


def _inputs(paths: list[Path]) -> dict[str, Path]:
    from pitchcal.pipeline.folder import InputError, collect_inputs

    try:
        return collect_inputs(paths, warn=lambda m: typer.echo(m, err=True))
    except InputError as e:
        raise typer.BadParameter(str(e)) from None


@app.command("calibrate")
def calibrate_cmd(
    inputs: list[Path] = typer.Argument(
        ..., help="Image files and/or folders (images at a folder's top level)."
    ),
    out: Path = typer.Option(..., "--out", help="Output folder (camera_<id>.json, overlays, summary.json)."),
    weights_keypoints: Path | None = typer.Option(None, "--weights-keypoints", help=WEIGHTS_KEYPOINTS_HELP),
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
    device: str = typer.Option("cpu", "--device", help=DEVICE_HELP),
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
    flip_below: float = typer.Option(0.9, "--flip-below", min=0.0, max=1.0, help=FLIP_BELOW_HELP),
    refine_image: bool = typer.Option(True, "--refine-image/--no-refine-image", help=REFINE_IMAGE_HELP),
    min_confidence: float = typer.Option(0.0, "--min-confidence", min=0.0, max=1.0, help=MIN_CONFIDENCE_HELP),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP),
    precision: str = typer.Option("auto", "--precision", help=PRECISION_HELP),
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
    hold_output(out)  # first: a second run on a busy --out is refused before anything heavy is imported
    wh = parse_wh(size)
    items = _inputs(inputs)
    if not items:
        fail(f"no images in {', '.join(map(str, inputs))} (expected image files or folders of images)")
    check_engine(engine, address)
    cal = build_calibrator(weights_keypoints, weights_lines, device, flip_test, refine_image, min_confidence,
                           backend, batch_size=batch, use_lines=lines, precision=precision, flip_below=flip_below,
                           threads=folder_threads(len(items), batch, workers, engine))  # fmt: skip
    from pitchcal.pipeline.folder import calibrate_folder
    from pitchcal.pipeline.runs import done_records, read_records
    from pitchcal.run import EngineError

    try:
        s = calibrate_folder(items, out, cal, batch=batch, size=wh, overlay=overlay, keypoints_out=keypoints_out,
                             workers=workers, engine=engine, address=address)  # fmt: skip
    except EngineError as e:
        fail(str(e))
    if list_results:
        for rec in done_records(read_records(out), out, s["run_key"]).values():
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
    weights_keypoints: Path | None = typer.Option(None, "--weights-keypoints", help=WEIGHTS_KEYPOINTS_HELP),
    weights_lines: Path | None = typer.Option(None, "--weights-lines", help="Line model safetensors."),
    batch: int = typer.Option(4, "--batch", "--batch-size", min=1, help=BATCH_HELP),
    device: str = typer.Option("cpu", "--device", help=DEVICE_HELP),
    flip_test: bool = typer.Option(True, "--flip-test/--no-flip-test", help=FLIP_TEST_HELP),
    flip_below: float = typer.Option(0.9, "--flip-below", min=0.0, max=1.0, help=FLIP_BELOW_HELP),
    refine_image: bool = typer.Option(True, "--refine-image/--no-refine-image", help=REFINE_IMAGE_HELP),
    min_confidence: float = typer.Option(0.0, "--min-confidence", min=0.0, max=1.0, help=MIN_CONFIDENCE_HELP),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP),
    precision: str = typer.Option("auto", "--precision", help=PRECISION_HELP),
) -> None:
    """The SoccerNet 2023 camera-calibration submission: cameras at 960x540, zipped flat."""
    if not images.is_dir():
        fail(f"--images {images}: no such folder (expected a folder of challenge images)")
    items = _inputs([images])
    if not items:
        fail(f"--images {images}: no images in this folder; no submission written")
    work_dir = work or out.with_name(out.stem + "_cameras")
    hold_output(work_dir)
    cal = build_calibrator(weights_keypoints, weights_lines, device, flip_test, refine_image, min_confidence, backend,
                           precision=precision, flip_below=flip_below,
                           threads=folder_threads(len(items), batch))  # fmt: skip
    from pitchcal.pipeline.folder import calibrate_folder

    s = calibrate_folder(items, work_dir, cal, batch=batch, size=(960, 540))
    out.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for fid in items:
            cam = work_dir / f"camera_{fid}.json"
            if cam.exists():
                z.write(cam, arcname=cam.name)
                n += 1
    typer.echo(f"wrote {out}: {n} cameras for {s['inputs']} images ({s['not_found']} without a camera)")
