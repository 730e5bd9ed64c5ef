"""``pitchcal evaluate-homography``: IoU_part / IoU_whole of field homographies (the WorldCup 2014 benchmark).

Parses the options, calls :func:`pitchcal.evaluate.evaluate_homography_folders` and prints the summary; the
definitions and file conventions are in :mod:`pitchcal.evaluate.homography_iou` and ``docs/homography-iou.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from pitchcal.cli.app import app, fail, parse_wh


@app.command("evaluate-homography")
def evaluate_homography(
    gt: Path = typer.Option(
        ...,
        "--gt",
        help="Ground truth: a folder of <id>.homographyMatrix (9 numbers as text) or <id>_homography.npy, "
        "each image px -> the WC14 template in yards (origin at a corner).",
    ),
    pred: Path = typer.Option(
        ...,
        "--pred",
        help="Predictions: a folder of camera_<id>.json / <id>.json (SoccerNet camera JSON, its ground-plane "
        "homography) or <id>_homography.npy / <id>.homographyMatrix (as the ground truth).",
    ),
    image_size: str = typer.Option(
        "1280x720", "--image-size", help="The frames' size WxH: the ground truth's pixels (WC14: 1280x720)."
    ),
    json_out: Path | None = typer.Option(None, "--json", help="Write the summary JSON here (atomically)."),
    csv_out: Path | None = typer.Option(
        None,
        "--csv",
        help="Write one CSV row per ground-truth frame here: id, iou_part, iou_whole, iou_whole_image, status.",
    ),
) -> None:
    """IoU_part and IoU_whole (mean and median) of predicted field homographies against the true ones, as
    Jiang et al. (WACV 2020) define them for the WorldCup 2014 benchmark. Frames without a prediction count
    as missing (completeness), not as 0. Also the image-space whole IoU of KpSFR's code (which NBJW's WC14
    evaluation uses)."""
    from pitchcal._io import atomic_write
    from pitchcal.evaluate import HomographyFileError, evaluate_homography_folders
    from pitchcal.evaluate.homography_iou import frames_csv

    image_wh = parse_wh(image_size) or (1280, 720)
    try:
        frames, summary = evaluate_homography_folders(gt, pred, image_wh)
    except HomographyFileError as e:
        fail(str(e))
    typer.echo(f"homography IoU, {gt} vs {pred} ({image_wh[0]}x{image_wh[1]} px)")
    typer.echo(
        f"  frames {summary.frames}, predicted {summary.predicted} (completeness {summary.completeness:.4f})"
    )
    for name, label in (
        ("part", "IoU_part "),
        ("whole", "IoU_whole"),
        ("whole_image", "IoU_whole, image space (KpSFR)"),
    ):
        mean, median = getattr(summary, f"iou_{name}_mean"), getattr(summary, f"iou_{name}_median")
        cells = "no prediction" if mean is None else f"mean {mean:.4f}  median {median:.4f}"
        typer.echo(f"  {label} {cells}")
    if summary.errors:
        typer.echo(f"  {len(summary.errors)} frame(s) could not be read, e.g. {summary.errors[0]['id']}: "
                   f"{summary.errors[0]['error']}")  # fmt: skip
    if json_out is not None:
        atomic_write(json_out, json.dumps(summary.to_dict(), indent=1) + "\n")
    if csv_out is not None:
        atomic_write(csv_out, frames_csv(frames))
