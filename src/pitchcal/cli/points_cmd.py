"""``pitchcal import-keypoints`` (32-keypoint datasets -> training folders) and ``pitchcal evaluate-points``
(predicted cameras against hand-labelled points on real frames)."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import typer

from pitchcal._io import is_disk_error
from pitchcal.cli.app import app, fail, hold_output, parse_wh


def _json_number(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 4)


def _import_frames(
    pairs: list[tuple[Path, Path]], out: Path, wh: tuple[int, int], fmt: str, max_rmse: float, progress: bool
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[float]]:
    """Fit and write each (image, label file) -> (the written frames' labels records, skipped records with their
    reason, the written frames' fit RMSE in px). One bad frame never stops the batch."""
    from pitchcal.datasets import kp32
    from pitchcal.run import track_progress

    labels: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    rmses: list[float] = []
    seen: set[str] = set()
    for img, lab in track_progress(pairs, "importing", quiet=not progress):
        try:
            frame, image = kp32.import_frame(img, lab, wh, fmt, max_rmse)
            if frame.id in seen:
                frame.reason = f"DUPLICATE_ID: {frame.id}"
            if frame.ok and image is not None:
                kp32.write_frame(out, frame, image)
        except Exception as e:  # one bad frame never stops the batch (a full or read-only disk does)
            if is_disk_error(e):
                raise
            skipped.append({"id": kp32.frame_id_of(img.name), "source": str(img), "reason": f"UNEXPECTED: {e!r}"})
            continue
        seen.add(frame.id)
        for w in frame.warnings:
            typer.echo(f"warning: {img.name}: {w}", err=True)
        if frame.ok:
            labels.append(kp32.labels_record(frame) | {"fit_rmse_px": round(frame.rmse_px, 3)})
            rmses.append(frame.rmse_px)
        else:
            skipped.append({"id": frame.id, "source": frame.source, "reason": frame.reason})
    return labels, skipped, rmses


@app.command("import-keypoints")
def import_keypoints(
    dataset: Path = typer.Argument(..., help="Dataset folder: train/, valid/ (images/ + labels/), or one split."),
    out: Path = typer.Option(..., "--out", help="Training folder to write (pitchcal train --data OUT)."),
    fmt: str = typer.Option("yolo-pose-32", "--format", help="Label layout: yolo-pose-32 (roboflow/sports)."),
    size: str = typer.Option("960x540", "--size", help="WxH of the written frames (restores 16:9 exports)."),
    max_rmse: float = typer.Option(
        4.0, "--max-rmse", min=0.0, help="Skip a frame whose fitted camera misses its labels by more (px RMS)."
    ),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Import a 32-keypoint dataset (YOLOv8-pose / Roboflow export) as a pitchcal training folder.

    Each frame is resized to --size, a full camera is fitted to its labelled points with the calibration
    engine, and the frame is written only when that camera explains every label within --max-rmse:
    <id>.jpg, <id>.json (SoccerNet polylines of the markings the camera sees), cameras/camera_<id>.json and a
    line in labels.jsonl ({"id", "clip", "format", "image_wh", "points": [[k, x, y], ...]}, pixels of the
    written image). Skipped frames are reported with their reason in skipped.jsonl; summary.json has the
    counts and the fit RMSE median / p95. A rerun rewrites the folder's labels from scratch.
    """
    import numpy as np

    from pitchcal.datasets import kp32

    wh = parse_wh(size)
    assert wh is not None
    if fmt not in kp32.FORMATS:
        fail(f"unknown --format {fmt!r}; known: {', '.join(kp32.FORMATS)}")
    if not dataset.is_dir():
        fail(f"dataset folder {dataset} does not exist")
    pairs = list(kp32.find_frames(dataset))
    if not pairs:
        fail(f"no images in {dataset} (expected */images/*.jpg with */labels/*.txt)")
    hold_output(out)
    labels, skipped, rmses = _import_frames(pairs, out, wh, fmt, max_rmse, progress)
    _write_jsonl(out / "labels.jsonl", labels)
    _write_jsonl(out / "skipped.jsonl", skipped)
    reasons = Counter(str(s["reason"]).split(":")[0] for s in skipped)
    summary = {
        "dataset": str(dataset),
        "format": fmt,
        "image_wh": list(wh),
        "max_rmse_px": max_rmse,
        "frames": len(pairs),
        "written": len(labels),
        "skipped": len(skipped),
        "skipped_by_reason": dict(reasons),
        "fit_rmse_median_px": _json_number(float(np.median(rmses))) if rmses else None,
        "fit_rmse_p95_px": _json_number(float(np.percentile(rmses, 95))) if rmses else None,
        "clips": dict(Counter(str(r["clip"]) for r in labels)),
    }
    from pitchcal._io import atomic_write

    atomic_write(out / "summary.json", json.dumps(summary, indent=2))
    typer.echo(
        f"wrote {len(labels)} of {len(pairs)} frames to {out} "
        f"(fit RMSE median {summary['fit_rmse_median_px']} px, p95 {summary['fit_rmse_p95_px']} px); "
        f"skipped {len(skipped)}" + (f": {dict(reasons)}" if reasons else "")
    )
    if not labels:
        raise typer.Exit(1)


def _write_jsonl(path: Path, rows: list[dict[str, Any]]) -> None:
    from pitchcal._io import atomic_write

    atomic_write(path, "".join(json.dumps(r) + "\n" for r in rows))


@app.command("evaluate-points")
def evaluate_points_cmd(
    labels: Path = typer.Option(..., "--labels", help="labels.jsonl (pitchcal import-keypoints writes it)."),
    pred: Path = typer.Option(..., "--pred", help="Folder of predicted camera_<id>.json files."),
    thresholds: list[float] = typer.Option(
        [5.0, 10.0, 20.0], "--threshold", "-t", help="Pixel thresholds (repeatable)."
    ),
    json_out: Path | None = typer.Option(None, "--json", help="Write the summary (and per-clip table) here."),
    per_image: Path | None = typer.Option(None, "--per-image", help="Write one JSON line per frame here."),
) -> None:
    """Score predicted cameras against hand-labelled pitch points on real frames.

    Each labelled point's pitch position (z = 0, distortion included) is projected with the frame's camera;
    its distance to the label is the error (a point behind the camera is a miss). Prints completeness,
    pck@t (labelled points within t px), acc@t (frames with a camera whose every point is within t px),
    all@t (the same over all frames) and the median of the per-frame median errors, overall and per clip.
    """
    from rich.console import Console
    from rich.table import Table

    from pitchcal._io import atomic_write
    from pitchcal.datasets.kp32 import LabelError, read_labels
    from pitchcal.evaluate.point_metric import evaluate_points, summarise

    if not labels.is_file():
        fail(f"labels file {labels} does not exist")
    if not pred.is_dir():
        fail(f"prediction folder {pred} does not exist")
    try:
        records = read_labels(labels)
    except LabelError as e:
        fail(str(e))
    if not records:
        fail(f"{labels} has no labelled frames")
    summary, rows = evaluate_points(records, pred, thresholds)
    clips: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        clips.setdefault(str(r["clip"]), []).append(r)
    per_clip = {c: summarise(rs, thresholds) for c, rs in sorted(clips.items())}
    table = Table(title=f"labelled points: {pred}")
    keys = ["frames", "completeness"] + [f"{m}@{t:g}" for t in thresholds for m in ("pck", "all")] + ["median_px"]
    table.add_column("clip")
    for k in keys:
        table.add_column(k, justify="right")

    def cells(s: dict[str, Any]) -> list[str]:
        return [str(s[k]) if k == "frames" else f"{s[k]:.3f}" for k in keys]

    if len(per_clip) > 1:
        for c, s in per_clip.items():
            table.add_row(c, *cells(s))
    table.add_row("[bold]all[/bold]", *cells(summary))
    Console().print(table)
    errors = [r for r in rows if "error" in r]
    for r in errors[:10]:
        typer.echo(f"warning: camera_{r['id']}.json: {r['error']}", err=True)
    if json_out is not None:
        clean = {k: (_json_number(v) if isinstance(v, float) else v) for k, v in summary.items()}
        clean["per_clip"] = {
            c: {k: (_json_number(v) if isinstance(v, float) else v) for k, v in s.items()} for c, s in per_clip.items()
        }
        clean["errors"] = [{"id": r["id"], "error": r["error"]} for r in errors]
        atomic_write(json_out, json.dumps(clean, indent=2))
    if per_image is not None:
        lines = []
        for r in rows:
            r = dict(r, distances=[_json_number(d) for d in r["distances"]])
            lines.append(json.dumps(r) + "\n")
        atomic_write(per_image, "".join(lines))
