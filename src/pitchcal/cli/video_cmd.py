"""``pitchcal video``: video calibration (``project``, ``minimap`` and ``tracks`` live in :mod:`.project_cmd`)."""

from __future__ import annotations

import functools
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from pitchcal.cli.app import app, fail, hold_output
from pitchcal.cli.options import (
    BACKEND_HELP,
    DEVICE_HELP,
    FLIP_BELOW_HELP,
    FLIP_TEST_HELP,
    PRECISION_HELP,
    WEIGHTS_KEYPOINTS_HELP,
    build_calibrator,
    check_engine,
)

if TYPE_CHECKING:
    from pitchcal.pipeline.runs import RunKey

log = logging.getLogger(__name__)


@app.command("video")
def video_cmd(
    inputs: list[Path] = typer.Argument(
        ..., help="The video file(s) (anything FFmpeg decodes, e.g. mp4, mkv, avi, ts)."
    ),
    out: Path = typer.Option(
        ..., "--out", help="Output folder: cameras.jsonl, summary.json, overlay.mp4, raw.jsonl (several "
        "videos: one subfolder per video, named by its file stem)."
    ),
    every: int = typer.Option(1, "--every", min=1, help="Calibrate every N-th frame."),
    batch: int = typer.Option(8, "--batch", "--batch-size", min=1, help="Frames per model batch (32-128 on a GPU)."),
    overlay: bool = typer.Option(
        False, "--overlay", help="Also write overlay.mp4 (the stabilised pitch on the frames)."
    ),
    no_smooth: bool = typer.Option(
        False, "--no-smooth", help="Keep the per-frame cameras (cuts only, no smoothing)."
    ),
    window: int = typer.Option(
        8, "--window", min=1, help="Smoother half-width in processed frames (the maximum lag)."
    ),
    weights_keypoints: Path | None = typer.Option(None, "--weights-keypoints", help=WEIGHTS_KEYPOINTS_HELP),
    weights_lines: Path | None = typer.Option(
        None, "--weights-lines", help="Line model safetensors (optional)."
    ),
    device: str = typer.Option("cpu", "--device", help=DEVICE_HELP),
    flip_test: bool = typer.Option(True, "--flip-test/--no-flip-test", help=FLIP_TEST_HELP),
    flip_below: float = typer.Option(
        0.9, "--flip-below", min=0.0, max=1.0,
        help=FLIP_BELOW_HELP + " In video, 0 (mirror only the frames without a camera) runs main-camera views "
        "1.1-1.5x faster with about the same track, but tracks hard views worse (bench/results/real_video.md).",
    ),
    backend: str = typer.Option("auto", "--backend", help=BACKEND_HELP),
    precision: str = typer.Option("auto", "--precision", help=PRECISION_HELP),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Local: calibration workers, decoding and the model overlapping them "
        "(default 1: calibration in a thread of this process; more: processes; the same files either way). Ray: workers, one video each "
        "(default: one per CPU)."
    ),
    keyframes: int = typer.Option(
        8, "--keyframes", min=1, help="Run the keypoint model at least every K-th frame, and at cuts, after a "
        "frame without a confident camera, or where following the markings fails; in between, the camera is "
        "followed on the frame's marking pixels (keeping the keyframe's lens); a stretch without a pitch gets the "
        "model on every 4th frame until it finds one. 1: the model on every frame (slower: "
        "bench/results/real_video.md)."
    ),
    engine: str = typer.Option("local", "--engine", help=r"local or ray (one task per video; needs pitchcal\[ray])."),
    address: str | None = typer.Option(
        None, "--address", help="The Ray cluster (default: start a local Ray on this machine)."
    ),
) -> None:
    """Calibrate broadcast videos: per-frame cameras, shot cuts, one centre per shot, smoothing, gap filling.

    Writes cameras.jsonl (one line per frame: index, timestamp, camera or null, confidence, shot, source; with --every N the frames between calibrated ones of a shot get cameras interpolated from them, "source": "interpolated"; the first line carries the video's fingerprint) and summary.json. Interrupted runs resume from raw.jsonl in the output folder.

    Exit codes: 0 done; 1 a video cannot be opened at all, no frame of it decodes, or bad weights (summary.json holds the error); 3 a video's data is cut short or corrupt: the frames decoded before the damage are calibrated and written, and summary.json has "truncated": true and the "error". A header that announces more frames than the file holds is not damage (its count is an estimate): summary.json has frames_header and frames_decoded. With several videos, each is done whatever happens to the others, and the exit code is the worst one.

    An mp4 cut short can be decoded only when it was written fast-start (its index first), as pitchcal's own mp4s are.
    """  # one line per paragraph: typer keeps the line breaks of help text
    hold_output(out)
    from pitchcal.players.jobs import run_video
    from pitchcal.run import rate_progress
    from pitchcal.video import VideoConfig

    check_engine(engine, address)
    stems = [p.stem for p in inputs]
    if len(set(stems)) != len(stems):
        fail("two videos have the same file name; their output folders would clash")
    outs = [out] if len(inputs) == 1 else [out / s for s in stems]
    cal = build_calibrator(weights_keypoints, weights_lines, device, flip_test=flip_test, backend=backend,
                           precision=precision, flip_below=flip_below)  # fmt: skip
    detect, key = make_detector(cal, workers if engine == "local" else 1)
    cfg = VideoConfig(smooth=not no_smooth, window=window)
    opts = {"every": every, "batch": batch, "overlay": overlay, "config": cfg, "keyframes": keyframes}
    jobs = list(zip(inputs, outs, strict=True))
    if engine == "ray":
        from pitchcal.pipeline.runs import calibrator_spec
        from pitchcal.players.jobs import detector_state, videos_on_ray
        from pitchcal.run import EngineError

        try:
            results = videos_on_ray(jobs, opts, functools.partial(detector_state, calibrator_spec(cal)), workers,
                                    address)  # fmt: skip
        except EngineError as e:
            fail(str(e))
    else:
        results = []
        for i, o in jobs:
            label = "video" if len(jobs) == 1 else f"video {len(results) + 1}/{len(jobs)}"
            with rate_progress(label, "frames") as tick:
                results.append(run_video(i, o, detect, key, opts, tick, workers or 1))
    codes = [_report_video(inp, summ, err, o, many=len(jobs) > 1) for (inp, summ, err), (_, o) in zip(results, jobs, strict=True)]
    if len(jobs) == 1 and results[0][1] is not None:
        typer.echo(json.dumps({"cameras": str(out / "cameras.jsonl"), "summary": str(out / "summary.json")}))
    if 1 in codes:
        raise typer.Exit(1)
    if EXIT_TRUNCATED in codes:
        raise typer.Exit(EXIT_TRUNCATED)


def _report_video(input: str, summary: dict[str, Any] | None, error: str | None, out: Path, many: bool) -> int:
    """Print what a video run did; its exit code (0, 1 not opened, 3 truncated)."""
    name = f"{input}: " if many else ""
    if summary is None:
        typer.echo(f"error: {name}{error}", err=True)
        return 1
    typer.echo(
        f"{name}{summary['frames_processed']} frames: {summary['with_camera_per_frame']} calibrated per frame, "
        f"{summary['with_camera']} with a camera after stabilising ({summary['filled']} filled), "
        + (f"{summary['interpolated']} between them interpolated, " if summary.get("interpolated") else "")
        + f"{len(summary['shots'])} shots, {summary['frames_per_second']:.1f} frames/s"
        + (f" -> {out}" if many else "")
    )
    if summary.get("error"):
        typer.echo(f"warning: {name}{summary['error']}", err=True)
    return EXIT_TRUNCATED if summary.get("truncated") else 0


EXIT_TRUNCATED = 3
"""Exit code of ``pitchcal video`` for a truncated or corrupt video (what was decoded is written)."""


def make_detector(cal: Any, workers: int | None = 1) -> tuple[Any, RunKey | str]:
    """The video detector of the command's Calibrator and its run key (:func:`pitchcal.players.jobs.detector_for`;
    a name of this module so that tests can stand in for the model)."""
    from pitchcal.players.jobs import detector_for

    return detector_for(cal, workers)
