"""``pitchcal project``, ``pitchcal minimap`` and ``pitchcal tracks``: players from image pixels to pitch metres."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

import typer

from pitchcal._io import atomic_write
from pitchcal.cli.app import app, fail, parse_wh

MAX_GAP_HELP = (
    "Longest run of frames without a camera filled by interpolating the cameras around it (0: none)."
)


@contextlib.contextmanager
def _user_errors() -> Iterator[None]:
    """Input problems found by the library: one line and exit code 2."""
    from pitchcal.players import PlayersInputError

    try:
        yield
    except PlayersInputError as e:
        fail(str(e))


def _emit(text: str, out: Path | None) -> None:
    if out is None:
        sys.stdout.write(text)
    else:
        atomic_write(out, text)


@app.command("project")
def project_cmd(
    points: Path = typer.Option(
        ...,
        "--points",
        help="Detections: a CSV with a header (x, y the foot point in pixels; optional frame, id; "
        "',' or ';' separated) or, with --format mot, a MOT file.",
    ),  # fmt: skip
    format: str = typer.Option(
        "csv",
        "--format",
        help="csv, or mot: 'frame,id,left,top,width,height,...' without a header, frames "
        "counted from 1; the foot point is the bottom centre of the box.",
    ),  # fmt: skip
    frame_base: int | None = typer.Option(
        None,
        "--frame-base",
        help="The number of the video's first frame in the file: 0 (default for csv, as "
        "`pitchcal video` counts) or 1 (default for mot). Output frames are 0-based.",
    ),  # fmt: skip
    camera: Path | None = typer.Option(None, "--camera", help="A camera_<id>.json (SoccerNet format)."),
    cameras: Path | None = typer.Option(
        None,
        "--cameras",
        help="cameras.jsonl of `pitchcal video` (or its folder); the points then need frames.",
    ),
    video: Path | None = typer.Option(
        None, "--video", help="The video the detections come from: refuse cameras made from another video."
    ),
    out: Path | None = typer.Option(None, "--out", help="Output CSV (default: standard output)."),
    inverse: bool = typer.Option(False, "--inverse", help="Pitch metres (x, y[, z]) -> image pixels (u, v)."),
    z: float = typer.Option(
        0.0, "--z", help="Plane height in metres, z down (0 = ground; a head is about -1.8)."
    ),
    image_size: str | None = typer.Option(
        None,
        "--image-size",
        help="WxH of the frames the points were read from, when it differs from the "
        "cameras' (they are rescaled).",
    ),  # fmt: skip
    max_gap: int = typer.Option(12, "--max-gap", min=0, help=MAX_GAP_HELP),
    margin: float = typer.Option(
        5.0, "--off-pitch-margin", min=0.0, help="Metres outside the touch and goal lines before off_pitch."
    ),
    x_column: str = typer.Option("x", "--x-column", help="Column of x."),
    y_column: str = typer.Option("y", "--y-column", help="Column of y."),
    frame_column: str = typer.Option(
        "frame", "--frame-column", help="Column of the frame index (with --cameras)."
    ),
    id_column: str = typer.Option("id", "--id-column", help="Column of the track id."),
) -> None:
    """Image pixels -> pitch metres (players' foot points from any detector or tracker), or back with --inverse.

    All input columns are kept; pitch_x, pitch_y, pitch_z are added (empty without an answer) with the camera used (measured, filled, interpolated) and flags: outside_image (the pixel is outside the camera's image), off_pitch (above the horizon or more than --off-pitch-margin outside the lines), no_camera (the frame has no camera). Frames between calibrated ones (`pitchcal video --every N`, short gaps) use cameras interpolated from the frames around them, up to --max-gap frames apart.
    """
    from pitchcal.players.files import ProjectRequest, project_file

    if format not in ("csv", "mot"):
        fail(f"--format must be csv or mot, got {format!r}")
    if frame_base not in (None, 0, 1):
        fail(f"--frame-base must be 0 or 1, got {frame_base}")
    req = ProjectRequest(
        points, camera, cameras, format, frame_base, inverse, z, parse_wh(image_size), video, max_gap, margin,
        {"x": x_column, "y": y_column, "frame": frame_column, "id": id_column},
    )  # fmt: skip
    with _user_errors():
        text, report, warnings = project_file(req)
    _emit(text, out)
    for w in warnings:
        typer.echo(f"warning: {w}", err=True)
    typer.echo(report, err=True)


@app.command("minimap")
def minimap_cmd(
    out: str = typer.Option(
        ...,
        "--out",
        help="A .png file (one picture), a .mp4 (one diagram per frame) or a folder of PNGs (an "
        "existing folder, a name without an extension, or a path ending with /).",
    ),  # fmt: skip
    points: Path | None = typer.Option(
        None,
        "--points",
        help="CSV of points: pitch_x, pitch_y (output of `pitchcal project`) or x, y in metres.",
    ),
    camera: Path | None = typer.Option(None, "--camera", help="A camera_<id>.json: draw its view."),
    cameras: Path | None = typer.Option(
        None, "--cameras", help="cameras.jsonl of `pitchcal video`: views per frame."
    ),
    pixels: bool = typer.Option(
        False, "--pixels", help="The CSV's x, y are image pixels: project them with the camera(s) first."
    ),
    frame: int | None = typer.Option(
        None,
        "--frame",
        help="With a .png: draw this frame (default: the points of every frame on one diagram).",
    ),
    group_column: str | None = typer.Option(
        "team", "--group-column", help="Column that colours points (e.g. team)."
    ),
    label_column: str | None = typer.Option(
        None, "--label-column", help="Column drawn next to each point (e.g. id)."
    ),
    frame_column: str = typer.Option("frame", "--frame-column", help="Column of the frame index."),
    max_gap: int = typer.Option(12, "--max-gap", min=0, help=MAX_GAP_HELP),
    video: Path | None = typer.Option(
        None,
        "--video",
        help="With an .mp4 --out: every frame of this video beside its minimap (its frame rate).",
    ),
    fps: float = typer.Option(25.0, "--fps", help="Frame rate of an mp4 output."),
    scale: float = typer.Option(8.0, "--scale", help="Pixels per metre of the diagram."),
) -> None:
    """Draw points (players, the ball) on a pitch diagram with the camera's view: one PNG, PNGs per frame, or an mp4.

    The view is drawn to the horizon or the diagram's edge; frames between calibrated ones use interpolated cameras.
    """
    from pitchcal.players.files import MinimapRequest, minimap_file

    req = MinimapRequest(out, points, camera, cameras, pixels, frame, video, max_gap, fps, scale,
                         {"frame": frame_column, "group": group_column, "label": label_column})  # fmt: skip
    with _user_errors():
        message = minimap_file(req)
    typer.echo(message)


@app.command("tracks")
def tracks_cmd(
    points: Path = typer.Option(
        ...,
        "--points",
        help="Output of `pitchcal project` (id, frame, pitch_x, pitch_y), or any CSV of id, frame "
        "and pitch metres.",
    ),  # fmt: skip
    out: Path | None = typer.Option(None, "--out", help="Tracks CSV (default: standard output)."),
    summary: Path | None = typer.Option(None, "--summary", help="Also write the per-track summary as a CSV."),
    fps: float = typer.Option(25.0, "--fps", min=1.0, help="Frames per second of the frame numbers."),
    noise: float = typer.Option(
        0.3, "--noise", min=0.01, help="Jitter of the positions in metres (more: smoother)."
    ),
    accel: float = typer.Option(
        3.0,
        "--accel",
        min=0.1,
        help="Players' acceleration in m/s^2 (more: follows turns faster, smooths less).",
    ),  # fmt: skip
    max_gap: float = typer.Option(
        0.5, "--max-gap", min=0.0, help="Seconds without a position that split a track."
    ),
    x_column: str | None = typer.Option(
        None, "--x-column", help="Column of x metres (default: pitch_x when there is one, else x)."
    ),
    y_column: str | None = typer.Option(
        None, "--y-column", help="Column of y metres (default: pitch_y when there is one, else y)."
    ),
    frame_column: str = typer.Option("frame", "--frame-column", help="Column of the frame index."),
    id_column: str = typer.Option("id", "--id-column", help="Column of the track id."),
) -> None:
    """Players' tracks in metres: positions smoothed (a Kalman smoother for 25-50 fps jitter), speed and distance.

    One output row per input position (rows flagged off_pitch by `pitchcal project` are left out; gaps stay gaps; a gap over --max-gap seconds splits the track into segments and no distance is counted across it): id, frame, time_s, x, y, vx, vy, speed (m/s), segment, raw_x, raw_y, outlier. A short summary per track (frames, seconds, distance_m, mean and max speed) is printed and written with --summary.
    """
    from pitchcal.players import TrackConfig
    from pitchcal.players.files import tracks_file

    cfg = TrackConfig(fps=fps, noise_m=noise, accel_mps2=accel, max_gap_s=max_gap)
    with _user_errors():
        tracks = tracks_file(
            points, cfg, {"x": x_column, "y": y_column, "frame": frame_column, "id": id_column}
        )
    _emit(tracks.to_csv(), out)
    if summary is not None:
        atomic_write(summary, tracks.summary_csv())
    for s in tracks.summary[:30]:
        typer.echo(
            f"track {s['id']}: {s['frames']} frames, {s['seconds']} s, {s['distance_m']} m, mean "
            f"{s['mean_speed_mps']} m/s, max {s['max_speed_mps']} m/s", err=True,
        )  # fmt: skip
    if len(tracks.summary) > 30:
        typer.echo(f"... {len(tracks.summary) - 30} more tracks", err=True)
