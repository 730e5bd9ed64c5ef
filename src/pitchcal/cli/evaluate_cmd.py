"""``pitchcal evaluate`` (the SoccerNet camera metric) and ``pitchcal evaluate-keypoints`` (the keypoint metric).

The library (:mod:`pitchcal.evaluate`) is imported inside the commands, so ``pitchcal --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from pitchcal.cli.app import app


@app.command("evaluate")
def evaluate(
    gt: Path = typer.Option(
        ...,
        "--gt",
        help="Ground truth: a folder or zip of SoccerNet <id>.json annotations (top level, or its one split "
        "subfolder when the top level holds none).",
    ),
    pred: Path = typer.Option(
        ...,
        "--pred",
        help="Predictions: a folder or zip of camera_<id>.json, flat or under one split folder, or the "
        "cameras.jsonl of `pitchcal video` (frame N predicts the annotation <N>.json, e.g. 000012.json).",
    ),
    width: int = typer.Option(
        960, "--width", help="Evaluation image width (px); cameras are taken as given."
    ),
    height: int = typer.Option(540, "--height", help="Evaluation image height (px)."),
    threshold: list[float] = typer.Option(  # noqa: B006 - typer needs a list default
        [],
        "--threshold",
        "-t",
        help="Accuracy threshold in px (repeatable; default 5, 10 and 20). 5 px is always computed (the Score).",
    ),
    json_out: Path | None = typer.Option(None, "--json", help="Write the summary JSON here (atomically)."),
    per_image: Path | None = typer.Option(
        None, "--per-image", help="Write one JSON line per GT frame here (acc@t..., missing, or error)."
    ),
    workers: int = typer.Option(0, "--workers", "-j", help="Worker processes (0 = all cores)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Score predicted cameras with the SoccerNet Camera Calibration metric (identical to the official
    evaluator): Acc@t, completeness, Score = completeness x Acc@5, precision, recall, per-class figures."""
    from pitchcal._io import atomic_write
    from pitchcal.evaluate import DiscoveryError, aggregate, find_ground_truth, find_predictions
    from pitchcal.evaluate import normalise_thresholds as norm
    from pitchcal.evaluate.parallel import default_workers, run_evaluation
    from pitchcal.evaluate.report import print_summary

    if width < 2 or height < 2:
        raise typer.BadParameter("--width and --height must be at least 2 px")
    try:
        thresholds = norm(threshold or None)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None
    try:
        gt_src, ids = find_ground_truth(gt)
        pred_src, preds = find_predictions(pred, gt_src.prefix.rstrip("/") or None, ids)
    except DiscoveryError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=2) from None
    if not preds:
        what = "camera matching a GT frame" if pred_src.texts is not None else "camera_<id>.json"
        typer.echo(f"warning: no {what} found in {pred}: every frame counts as missing", err=True)
    n_workers = workers if workers > 0 else default_workers()
    image_wh = (width, height)
    records = run_evaluation(gt_src, ids, pred_src, preds, image_wh, thresholds, n_workers, progress)
    summary = aggregate(records, thresholds, image_wh)
    print_summary(
        summary,
        f"SoccerNet camera calibration, {gt_src.describe()} vs {pred_src.describe()}",
        errors_in="--json" if json_out is not None else ("--per-image" if per_image is not None else None),
    )
    if json_out is not None:
        atomic_write(json_out, json.dumps(summary.to_dict(), indent=1) + "\n")
    if per_image is not None:
        lines = "".join(json.dumps(r.to_json()) + "\n" for r in records)
        atomic_write(per_image, lines)


@app.command("evaluate-keypoints")
def evaluate_keypoints_cmd(
    truth: Path = typer.Option(
        ..., "--truth", help="Keypoints JSONL of the truth (as `pitchcal keypoints`)."
    ),
    pred: Path = typer.Option(
        ..., "--pred", help='Predicted keypoints JSONL: the same schema plus "confidence": [57 numbers].'
    ),
    threshold: float = typer.Option(
        0.5, "--threshold", help="Confidence at or above which a predicted keypoint counts as detected."
    ),
    json_out: Path | None = typer.Option(None, "--json", help="Write the metrics JSON here (atomically)."),
) -> None:
    """The paper's keypoint metric: mean / median L2 (px) over the points present in both, and detection
    precision / recall (misses and false points counted separately)."""
    from rich.console import Console
    from rich.table import Table

    from pitchcal._io import atomic_write
    from pitchcal.evaluate import KeypointFileError, evaluate_keypoint_files
    from pitchcal.evaluate.report import percent

    try:
        report = evaluate_keypoint_files(truth, pred, threshold)
    except KeypointFileError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(code=2) from None
    m, errors, unmatched = report.metrics, report.errors, report.unmatched
    console = Console()
    table = Table(title=f"Keypoints: {truth.name} vs {pred.name} (confidence >= {threshold:g})")
    table.add_column("figure")
    table.add_column("value", justify="right")
    rows = [
        ("images (no prediction)", f"{m.images} ({m.missing_predictions})"),
        ("true points", str(m.true_points)),
        ("detected points", str(m.predicted_points)),
        ("matched (in both)", str(m.matched)),
        ("misses", str(m.misses)),
        ("false points", str(m.false_points)),
        ("mean L2 px", "-" if m.mean_l2_px is None else f"{m.mean_l2_px:.3f}"),
        ("median L2 px", "-" if m.median_l2_px is None else f"{m.median_l2_px:.3f}"),
        ("precision", percent(m.precision)),
        ("recall", percent(m.recall)),
    ]
    for name, value in rows:
        table.add_row(name, value)
    console.print(table)
    if unmatched:
        console.print(f"{len(unmatched)} predicted id(s) have no truth and are ignored, e.g. {unmatched[0]}")
    if errors:
        console.print(
            f"{len(errors)} record(s) skipped, e.g. {errors[0]['id']}: {errors[0]['error']}", markup=False
        )
    if json_out is not None:
        doc = m.to_dict()
        doc["errors"] = errors
        atomic_write(json_out, json.dumps(doc, indent=1) + "\n")
