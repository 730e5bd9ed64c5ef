"""``pitchcal evaluate`` (the SoccerNet camera metric) and ``pitchcal evaluate-keypoints`` (the keypoint metric).

The library (:mod:`pitchcal.evaluate`) is imported inside the commands, so ``pitchcal --help`` stays fast.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from pitchcal.cli.app import app
from pitchcal.run import rate_progress

if TYPE_CHECKING:
    from pitchcal.evaluate import FrameRecord, Source, Summary

_IN_PROCESS_BELOW = 96
"""Runs with fewer frames than this stay in one process: a worker pool costs more than it saves."""

# worker state, set once per process by _init_worker (inherited over fork)
_STATE: dict[str, Any] = {}


def _init_worker(
    gt: Source, pred: Source | None, image_wh: tuple[int, int], thresholds: tuple[float, ...]
) -> None:
    _STATE.update(gt=gt, pred=pred, image_wh=image_wh, thresholds=thresholds)


def _work(tasks: list[tuple[str, str | None]]) -> list[FrameRecord]:
    from pitchcal.evaluate import evaluate_sources_batch

    return evaluate_sources_batch(
        _STATE["gt"], tasks, _STATE["pred"], _STATE["image_wh"], _STATE["thresholds"]
    )


def default_workers() -> int:
    """All the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def run_evaluation(
    gt: Source,
    ids: list[str],
    pred: Source | None,
    preds: dict[str, str],
    image_wh: tuple[int, int],
    thresholds: tuple[float, ...],
    workers: int,
    progress: bool = True,
) -> list[FrameRecord]:
    """Score every GT frame (in GT order), in this process or a pool of forked workers."""
    import multiprocessing as mp

    from pitchcal.evaluate import BATCH_FRAMES

    tasks = [(i, preds.get(i)) for i in ids]
    batches = [tasks[k : k + BATCH_FRAMES] for k in range(0, len(tasks), BATCH_FRAMES)]
    records: list[FrameRecord] = []
    with rate_progress("evaluating", "frames", quiet=not progress, total=len(tasks), transient=True) as bar:
        if workers <= 1 or len(tasks) < _IN_PROCESS_BELOW:
            _init_worker(gt, pred, image_wh, thresholds)
            for batch in batches:
                records.extend(_work(batch))
                bar.advance(len(batch))
            return records
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else None)  # fork: no re-import in the workers
        chunk = max(1, min(4, len(batches) // (workers * 4)))
        with ctx.Pool(workers, initializer=_init_worker, initargs=(gt, pred, image_wh, thresholds)) as pool:
            for recs in pool.imap(_work, batches, chunksize=chunk):
                records.extend(recs)
                bar.advance(len(recs))
    return records


def _fmt(x: float | None, pct: bool = True) -> str:
    if x is None:
        return "-"
    return f"{100 * x:.2f}%" if pct else f"{x:.4f}"


def print_summary(summary: Summary, title: str, errors_in: str | None = "--json") -> None:
    """The results table (what the official script prints), then the errors (``errors_in``: the option whose
    file lists them all, None when no such file is written)."""
    from rich.console import Console
    from rich.table import Table

    from pitchcal.evaluate import SCORE_THRESHOLD, threshold_key

    console = Console()
    table = Table(title=title)
    table.add_column("threshold", justify="right")
    table.add_column("Acc@t", justify="right")
    table.add_column("completeness x Acc@t", justify="right")
    table.add_column("precision", justify="right")
    table.add_column("recall", justify="right")
    for t in summary.thresholds:
        acc = summary.accuracy[t]
        combined = None if acc is None else summary.completeness * acc
        name = f"{threshold_key(t)} px" + (" (Score)" if t == SCORE_THRESHOLD else "")
        table.add_row(name, _fmt(acc), _fmt(combined), _fmt(summary.precision[t]), _fmt(summary.recall[t]))
    console.print(table)
    console.print(
        f"frames {summary.frames}, predicted {summary.predicted}, completeness {summary.completeness:.4f}, "
        f"[bold]Score {_fmt(summary.score, pct=False)}[/bold] (completeness x Acc@5)"
    )
    if summary.errors:
        where = f" (all listed in {errors_in})" if errors_in else ""
        console.print(f"[yellow]{len(summary.errors)} frame(s) with errors[/yellow]{where}:")
        for e in summary.errors[:10]:
            console.print(f"  {e['id']}: {e['error']}", markup=False)
        if len(summary.errors) > 10:
            console.print(f"  ... and {len(summary.errors) - 10} more")
    if summary.warnings:
        console.print(f"[yellow]{len(summary.warnings)} warning(s)[/yellow], e.g. {summary.warnings[0]['id']}: "
                      f"{summary.warnings[0]['warning']}", markup=False)  # fmt: skip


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


def _keypoint_records(path: Path, role: str, errors: list[dict[str, str]]) -> dict[str, tuple[Any, Any]]:
    """A keypoints JSONL -> {id: (keypoints, confidences)}; a record that cannot be read is added to ``errors``
    (with its file and line, or its id) and passed over. A file that cannot be read at all exits with code 2."""
    from pitchcal.evaluate import keypoints_from_record

    out: dict[str, tuple[Any, Any]] = {}
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        typer.echo(f"error: cannot read {role} file {path}: {e}", err=True)
        raise typer.Exit(code=2) from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            frame_id = str(rec["id"])
        except (ValueError, TypeError, KeyError):
            errors.append({"id": f"{path.name}:{n}", "error": f"{role}: not a JSON record with an id"})
            continue
        if "error" in rec:
            errors.append({"id": frame_id, "error": f"{role}: {rec['error']}"})
            continue
        try:
            out[frame_id] = keypoints_from_record(rec)
        except ValueError as e:
            errors.append({"id": frame_id, "error": f"{role}: {e}"})
    return out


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
    from pitchcal.evaluate import evaluate_keypoints

    errors: list[dict[str, str]] = []
    truths = _keypoint_records(truth, "truth", errors)
    preds = _keypoint_records(pred, "prediction", errors)
    pairs = []
    for frame_id in sorted(truths):
        t_kp, _ = truths[frame_id]
        p = preds.get(frame_id)
        pairs.append((t_kp, None, None) if p is None else (t_kp, p[0], p[1]))
    m = evaluate_keypoints(pairs, threshold)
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
        ("precision", _fmt(m.precision)),
        ("recall", _fmt(m.recall)),
    ]
    for name, value in rows:
        table.add_row(name, value)
    console.print(table)
    unmatched = sorted(set(preds) - set(truths))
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
