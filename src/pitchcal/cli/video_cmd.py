"""``pitchcal video``, ``pitchcal project`` and ``pitchcal minimap``: video calibration and pitch coordinates."""

from __future__ import annotations

import csv
import functools
import io
import json
import logging
import math
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import typer

from pitchcal._io import atomic_write
from pitchcal.cli.app import app, fail, parse_wh, write_png
from pitchcal.cli.inference_cmd import check_engine, run_key

log = logging.getLogger(__name__)


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    try:
        text = path.read_text()
    except OSError as e:
        raise typer.BadParameter(f"cannot read {path}: {e}") from None
    reader = csv.DictReader(io.StringIO(text))
    if reader.fieldnames is None:
        raise typer.BadParameter(f"{path} is empty or has no header row")
    rows = list(reader)
    return [f.strip() for f in reader.fieldnames], [
        {k.strip(): (v or "").strip() for k, v in r.items() if k} for r in rows
    ]


def _float(v: str | None) -> float:
    try:
        return float(v) if v not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _load_camera(path: Path, image_wh: tuple[int, int] | None) -> Any:
    from pitchcal.camera import Camera, CameraFormatError

    try:
        cam = Camera.from_json(path)
    except (OSError, CameraFormatError) as e:
        raise typer.BadParameter(f"cannot read camera {path}: {e}") from None
    return cam.rescaled(image_wh) if image_wh is not None else cam


def _load_cameras(path: Path, image_wh: tuple[int, int] | None) -> dict[int, Any]:
    from pitchcal.video import read_cameras_jsonl

    if not path.is_file():
        raise typer.BadParameter(f"no such file: {path}")
    cams = {i: c for i, (c, _rec) in read_cameras_jsonl(path).items()}
    if image_wh is not None:
        cams = {i: (c.rescaled(image_wh) if c is not None else None) for i, c in cams.items()}
    return cams


def _write_csv(rows: Iterable[dict[str, Any]], fields: list[str], out: Path | None) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    if out is None:
        sys.stdout.write(buf.getvalue())
    else:
        atomic_write(out, buf.getvalue())


def _fmt(v: float, nd: int = 4) -> str:
    return "" if not math.isfinite(v) else f"{v:.{nd}f}"


# ---------------------------------------------------------------------------------------------- project
@app.command("project")
def project_cmd(
    points: Path = typer.Option(
        ..., "--points", help="CSV with a header; columns x, y (pixels, or metres with --inverse)."
    ),
    camera: Path | None = typer.Option(None, "--camera", help="A camera_<id>.json (SoccerNet format)."),
    cameras: Path | None = typer.Option(
        None, "--cameras", help="cameras.jsonl of `pitchcal video`; the CSV then needs a frame column."
    ),
    out: Path | None = typer.Option(None, "--out", help="Output CSV (default: standard output)."),
    inverse: bool = typer.Option(False, "--inverse", help="Pitch metres (x, y[, z]) -> image pixels (u, v)."),
    z: float = typer.Option(
        0.0, "--z", help="Plane height in metres, z down (0 = ground; a head is about -1.8)."
    ),
    image_size: str | None = typer.Option(
        None,
        "--image-size",
        help="WxH of the points' pixels when they differ from the camera's (it is rescaled).",
    ),
    x_column: str = typer.Option("x", "--x-column", help="Column of x."),
    y_column: str = typer.Option("y", "--y-column", help="Column of y."),
    frame_column: str = typer.Option(
        "frame", "--frame-column", help="Column of the frame index (with --cameras)."
    ),
) -> None:
    """Image pixels -> pitch metres (e.g. players' foot points from any detector), or back with --inverse.

    All input columns are kept; pitch_x, pitch_y, pitch_z (or u, v) are added, empty where the point has no
    answer (above the horizon, behind the camera, or a frame without a camera).
    """
    import numpy as np

    if (camera is None) == (cameras is None):
        raise typer.BadParameter("give exactly one of --camera and --cameras")
    wh = parse_wh(image_size)
    fields, rows = _read_csv(points)
    for col in (x_column, y_column):
        if col not in fields:
            raise typer.BadParameter(f"{points} has no column {col!r} (columns: {', '.join(fields)})")
    if cameras is not None and frame_column not in fields:
        raise typer.BadParameter(f"{points} has no frame column {frame_column!r} (needed with --cameras)")
    cam_by_frame = _load_cameras(cameras, wh) if cameras is not None else None
    single = _load_camera(camera, wh) if camera is not None else None
    xy = np.array(
        [[_float(r.get(x_column)), _float(r.get(y_column))] for r in rows], dtype=np.float64
    ).reshape(-1, 2)
    zc = np.array([_float(r.get("z")) if "z" in fields else z for r in rows]) if inverse else None
    new = ["u", "v"] if inverse else ["pitch_x", "pitch_y", "pitch_z"]
    result = np.full((len(rows), len(new)), np.nan)
    missing = 0
    groups: dict[int | None, list[int]] = {}
    for i, r in enumerate(rows):
        key = (
            None if cam_by_frame is None else int(_float(r.get(frame_column))) if r.get(frame_column) else -1
        )
        groups.setdefault(key, []).append(i)
    for key, idx in groups.items():
        cam = single if cam_by_frame is None else cam_by_frame.get(key) if key is not None else None
        if cam is None:
            missing += len(idx)
            continue
        sel = np.array(idx)
        if inverse:
            assert zc is not None
            world = np.column_stack([xy[sel], np.where(np.isfinite(zc[sel]), zc[sel], 0.0)])
            result[sel] = cam.pitch_to_image(world)
        else:
            result[sel] = cam.image_to_pitch(xy[sel], z=z)
    out_rows = []
    for i, r in enumerate(rows):
        rr: dict[str, Any] = dict(r)
        for k, name in enumerate(new):
            rr[name] = _fmt(float(result[i, k]), 2 if inverse else 4)
        out_rows.append(rr)
    _write_csv(out_rows, fields + [n for n in new if n not in fields], out)
    n_ok = int(np.all(np.isfinite(result), axis=1).sum())
    typer.echo(
        f"projected {n_ok} of {len(rows)} points" + (f" ({missing} without a camera)" if missing else ""),
        err=True,
    )


# ---------------------------------------------------------------------------------------------- minimap
@app.command("minimap")
def minimap_cmd(
    out: Path = typer.Option(
        ..., "--out", help="A .png (one image), a .mp4 (one frame per frame index) or a folder."
    ),
    points: Path | None = typer.Option(
        None,
        "--points",
        help="CSV of points: pitch_x, pitch_y (output of `pitchcal project`) or x, y in metres.",
    ),
    camera: Path | None = typer.Option(None, "--camera", help="A camera_<id>.json: draw its view footprint."),
    cameras: Path | None = typer.Option(
        None, "--cameras", help="cameras.jsonl of `pitchcal video`: footprints per frame."
    ),
    pixels: bool = typer.Option(
        False, "--pixels", help="The CSV's x, y are image pixels: project them with the camera(s) first."
    ),
    group_column: str | None = typer.Option(
        "team", "--group-column", help="Column that colours points (e.g. team)."
    ),
    label_column: str | None = typer.Option(
        None, "--label-column", help="Column drawn next to each point (e.g. id)."
    ),
    frame_column: str = typer.Option("frame", "--frame-column", help="Column of the frame index."),
    fps: float = typer.Option(25.0, "--fps", help="Frame rate of an mp4 output."),
    scale: float = typer.Option(8.0, "--scale", help="Pixels per metre of the diagram."),
) -> None:
    """Draw points (players, the ball) on a pitch diagram with the camera's view: one PNG, PNGs per frame, or an mp4.
    \f
    Long for a command: its options are the signature; the body reads the inputs and draws with draw.Minimap."""
    import numpy as np

    from pitchcal.draw import Minimap, MinimapStyle
    from pitchcal.video import VideoWriter

    if camera is not None and cameras is not None:
        raise typer.BadParameter("give at most one of --camera and --cameras")
    if points is None and camera is None and cameras is None:
        raise typer.BadParameter("nothing to draw: give --points and/or --camera/--cameras")
    if pixels and camera is None and cameras is None:
        fail("--pixels needs --camera or --cameras to project the pixels onto the pitch")
    if out.suffix and out.suffix.lower() not in (".png", ".mp4") and not out.is_dir():
        fail(f"--out {out}: expected a .png, a .mp4 or a folder (a name without an extension)")
    cam_by_frame = _load_cameras(cameras, None) if cameras is not None else None
    single = _load_camera(camera, None) if camera is not None else None
    per_frame: dict[int, list[dict[str, str]]] = {}
    has_frames = cam_by_frame is not None
    fields: list[str] = []
    if points is not None:
        fields, rows = _read_csv(points)
        has_frames = has_frames or frame_column in fields
        for r in rows:
            key = int(_float(r.get(frame_column))) if has_frames and r.get(frame_column) else 0
            per_frame.setdefault(key, []).append(r)
    frames = sorted(set(per_frame) | (set(cam_by_frame) if cam_by_frame is not None else set())) or [0]
    mm = Minimap(style=MinimapStyle(px_per_m=scale))

    def xy_of(rows: list[dict[str, str]], cam: Any) -> np.ndarray:
        if not rows:
            return np.zeros((0, 2))
        if pixels:
            if cam is None:
                return np.full((len(rows), 2), np.nan)
            px = np.array([[_float(r.get("x")), _float(r.get("y"))] for r in rows])
            return cam.image_to_pitch(px)[:, :2]
        if "pitch_x" in fields:
            return np.array([[_float(r.get("pitch_x")), _float(r.get("pitch_y"))] for r in rows])
        return np.array([[_float(r.get("x")), _float(r.get("y"))] for r in rows])

    def render(frame: int) -> np.ndarray:
        cam = single if cam_by_frame is None else cam_by_frame.get(frame)
        rows = per_frame.get(frame, [])
        groups = [r.get(group_column, "") for r in rows] if group_column and group_column in fields else None
        labels = [r.get(label_column, "") for r in rows] if label_column and label_column in fields else None
        cap = f"frame {frame}" if has_frames else None
        return mm.draw(cam, xy_of(rows, cam), groups, labels, caption=cap)

    if out.suffix.lower() == ".mp4":
        writer = VideoWriter(out, fps, mm.size_wh)
        try:
            for f in range(frames[0], frames[-1] + 1):
                writer.write(render(f))
        except BaseException:
            writer.abort()
            raise
        writer.close()
        typer.echo(f"wrote {out} ({frames[-1] - frames[0] + 1} frames)")
        return
    if out.suffix.lower() == ".png" and not has_frames:
        out.parent.mkdir(parents=True, exist_ok=True)
        _write_png(out, render(0))
        typer.echo(f"wrote {out}")
        return
    out.mkdir(parents=True, exist_ok=True)
    for f in frames:
        _write_png(out / f"minimap_{f:06d}.png", render(f))
    typer.echo(f"wrote {len(frames)} minimaps to {out}")


def _write_png(path: Path, img: Any) -> None:
    try:
        write_png(path, img)
    except ValueError:
        raise typer.BadParameter(f"cannot encode {path}") from None


# ---------------------------------------------------------------------------------------------- video
VideoOutcome = tuple[str, dict[str, Any] | None, str | None]
"""A video's input, its summary as a dict (None: not opened) and its error."""


def _videos_on_ray(
    jobs: list[tuple[Path, Path]], opts: dict[str, Any], setup: Callable[[], Any], workers: int | None,
    address: str | None,
) -> list[VideoOutcome]:  # fmt: skip
    """(input, output folder) jobs as Ray tasks, one video each, on workers built by ``setup`` (a progress bar
    counts videos); an engine that cannot start is a clean exit."""
    from pitchcal.run import EngineError, rate_progress, ray_map

    tasks = [(str(i), str(o), opts) for i, o in jobs]
    done: list[VideoOutcome] = []
    try:
        with rate_progress("videos", "videos") as tick:
            tick(0, len(jobs))
            for r in ray_map(video_task, tasks, setup, workers=workers, address=address):
                done.append(r)
                tick(len(done), len(jobs))
    except EngineError as e:
        fail(str(e))
    return done


@app.command("video")
def video_cmd(
    inputs: list[Path] = typer.Argument(
        ..., help="The video file(s) (anything OpenCV/FFmpeg decodes, e.g. mp4)."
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
    weights_keypoints: Path | None = typer.Option(
        None, "--weights-keypoints", help="Keypoint model safetensors (default: the embedded model)."
    ),
    weights_lines: Path | None = typer.Option(
        None, "--weights-lines", help="Line model safetensors (optional)."
    ),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda (fp16 on CUDA)."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Local: calibration workers, decoding and the model overlapping them "
        "(default 1: calibration in a thread of this process; more: processes; the same files either way). Ray: workers, one video each "
        "(default: one per CPU)."
    ),
    keyframes: int = typer.Option(
        1, "--keyframes", min=1, help="Run the keypoint model at least every K-th frame (and at cuts, or where "
        "following the markings fails); in between, the camera is followed on the frame's marking pixels. 1 (the "
        "default): the model on every frame. 4: about 2x less CPU per frame on main-camera shots, but on clips "
        "with close-ups and cuts the followed cameras fit the markings worse (bench/results/real_video.md)."
    ),
    engine: str = typer.Option("local", "--engine", help="local or ray (one task per video; needs pitchcal[ray])."),
    address: str | None = typer.Option(
        None, "--address", help="The Ray cluster (default: start a local Ray on this machine)."
    ),
) -> None:
    """Calibrate broadcast videos: per-frame cameras, shot cuts, one centre per shot, smoothing, gap filling.

    Writes cameras.jsonl (one line per processed frame: index, timestamp, camera or null, confidence, shot, source) and summary.json. Interrupted runs resume from raw.jsonl in the output folder.

    Exit codes: 0 done; 1 a video cannot be opened at all, or bad weights (summary.json holds the error); 3 a video is truncated or corrupt: the frames decoded before the damage are calibrated and written, and summary.json has "truncated": true and the "error". With several videos, each is done whatever happens to the others, and the exit code is the worst one.

    An mp4 cut short can be decoded only when it was written fast-start (its index first), as pitchcal's own mp4s are.
    """  # one line per paragraph: typer keeps the line breaks of help text
    from pitchcal.run import rate_progress
    from pitchcal.video import VideoConfig

    check_engine(engine, address)
    stems = [p.stem for p in inputs]
    if len(set(stems)) != len(stems):
        fail("two videos have the same file name; their output folders would clash")
    outs = [out] if len(inputs) == 1 else [out / s for s in stems]
    detect, key = make_detector(weights_keypoints, weights_lines, device, workers if engine == "local" else 1)
    cfg = VideoConfig(smooth=not no_smooth, window=window)
    opts = {"every": every, "batch": batch, "overlay": overlay, "config": cfg, "keyframes": keyframes}
    jobs = list(zip(inputs, outs, strict=True))
    if engine == "ray":
        setup = functools.partial(detector_state, weights_keypoints, weights_lines, device)
        results = _videos_on_ray(jobs, opts, setup, workers, address)
    else:
        results = []
        for i, o in jobs:
            label = "video" if len(jobs) == 1 else f"video {len(results) + 1}/{len(jobs)}"
            with rate_progress(label, "frames") as tick:
                results.append(_run_video(i, o, detect, key, opts, tick, workers or 1))
    codes = [_report_video(inp, summ, err, o, many=len(jobs) > 1) for (inp, summ, err), (_, o) in zip(results, jobs, strict=True)]
    if len(jobs) == 1 and results[0][1] is not None:
        typer.echo(json.dumps({"cameras": str(out / "cameras.jsonl"), "summary": str(out / "summary.json")}))
    if 1 in codes:
        raise typer.Exit(1)
    if EXIT_TRUNCATED in codes:
        raise typer.Exit(EXIT_TRUNCATED)


def _run_video(
    input: Path, out: Path, detect: Any, key: str, opts: dict[str, Any],
    progress: Callable[[int, int | None], None] | None, workers: int | None = 1,
) -> VideoOutcome:  # fmt: skip
    """One video -> (input, its summary as a dict or None, the error of a video that cannot be opened).

    ``workers``: the local run's calibration workers (batches in flight: :func:`pitchcal.run.pipeline_threads`);
    None, one batch at a time (a Ray task: its actor holds one CPU, and the actors are the parallelism)."""
    from pitchcal.run import pipeline_threads
    from pitchcal.video import FollowConfig, VideoError, process_video

    threads = 1 if workers is None else pipeline_threads(workers, int(opts["batch"]))
    follow = FollowConfig(every=int(opts.get("keyframes", 1)))
    try:
        s = process_video(input, out, detect, opts["config"], every=opts["every"], batch=opts["batch"],
                          overlay=opts["overlay"], progress=progress, run_key=key, workers=threads,
                          keyframes=follow)  # fmt: skip
    except VideoError as e:
        return str(input), None, str(e)
    return str(input), s.to_dict(), None


def detector_state(weights_keypoints: Path | None, weights_lines: Path | None, device: str) -> tuple[Any, str]:
    """A Ray worker's state: its detector and run key (built once per worker)."""
    return make_detector(weights_keypoints, weights_lines, device)


def video_task(
    state: tuple[Any, str], task: tuple[str, str, dict[str, Any]]
) -> VideoOutcome:
    """A Ray task: one video with the worker's detector, one batch at a time (the actor holds one CPU: measured
    on 2 cores, two workers 1.72x one, where two batches in flight per task gave 1.34x), no progress bar (the
    driver counts videos)."""
    input, out, opts = task
    return _run_video(Path(input), Path(out), state[0], state[1], opts, None, workers=None)


def _report_video(input: str, summary: dict[str, Any] | None, error: str | None, out: Path, many: bool) -> int:
    """Print what a video run did; its exit code (0, 1 not opened, 3 truncated)."""
    name = f"{input}: " if many else ""
    if summary is None:
        typer.echo(f"error: {name}{error}", err=True)
        return 1
    typer.echo(
        f"{name}{summary['frames_processed']} frames: {summary['with_camera_per_frame']} calibrated per frame, "
        f"{summary['with_camera']} with a camera after stabilising ({summary['filled']} filled), "
        f"{len(summary['shots'])} shots, {summary['frames_per_second']:.1f} frames/s"
        + (f" -> {out}" if many else "")
    )
    if summary.get("error"):
        typer.echo(f"warning: {name}{summary['error']}", err=True)
    return EXIT_TRUNCATED if summary.get("truncated") else 0


EXIT_TRUNCATED = 3
"""Exit code of ``pitchcal video`` for a truncated or corrupt video (what was decoded is written)."""


def make_detector(
    weights_keypoints: Path | None, weights_lines: Path | None, device: str, workers: int | None = 1
) -> tuple[Any, str]:
    """A video detector around :class:`pitchcal.inference.Calibrator` (torch imported here, not at start-up) and
    its run key (what its results depend on: a resumed run reuses only results of the same one).

    With ``workers`` > 1 its per-frame calibrations run in that many processes (:class:`pitchcal.run.SolvePool`);
    the detector may then be called from several threads at once."""
    from pitchcal.video import FrameCalibration

    try:
        from pitchcal.inference import Calibrator, WeightsError
    except ImportError as e:
        typer.echo(f"error: the inference module is not available ({e}); install pitchcal[models]", err=True)
        raise typer.Exit(1) from None
    try:
        cal = Calibrator(weights_keypoints=weights_keypoints, weights_lines=weights_lines, device=device)
    except WeightsError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(1) from None

    pool = None
    if workers is not None and workers > 1:
        from pitchcal.run import SolvePool

        pool = SolvePool(cal, workers)

    def detect(frames: list[Any]) -> list[FrameCalibration]:
        out = []
        for r in cal.calibrate_batch(frames, solve_pool=pool):
            out.append(
                FrameCalibration(
                    index=-1,
                    camera=r.camera,
                    confidence=r.confidence,
                    keypoints=r.keypoints_used,
                    reason=None if r.camera is not None else r.reason,
                    on_marking=_on_marking(r.image_refinement),
                )
            )
        return out

    return detect, run_key(cal, None)


def _on_marking(refinement: dict[str, Any] | None) -> float | None:
    """The returned camera's share on the marking pixels, from an ImageResult's ``image_refinement``."""
    final = (refinement or {}).get("final")
    return None if not final else float(final["on_marking"])
