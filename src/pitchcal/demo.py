"""``python -m pitchcal.demo`` (what ``make demo`` runs): the main jobs, on data the repo ships or makes.

1. The metric: score the shipped NBJW fixture cameras (``tests/data/sn22/nbjw``) against their real SoccerNet
   annotations (``tests/data/sn22/gt``), and check every per-image value against the official evaluator's.
2. The calibration engine: calibrate the shipped real annotations (``tests/data/oracle``) from their derived
   keypoints and annotated lines (oracle mode) and score the cameras.
3. Images to cameras: render a few synthetic broadcast frames (a seed never used in training), calibrate them with
   the embedded default model, print each frame's result and the Score against their ground truth, and write the
   overlays and minimaps to ``out/demo/``.
4. Real frames: import the six shipped real broadcast frames with hand-labelled keypoints
   (``tests/data/real_kp32``, CC BY 4.0, from clips held out from training), calibrate them with the default model
   as ``pitchcal calibrate`` does, and print each frame's labelled-point errors (overlays in ``out/demo/real``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from pitchcal._io import read_jsonl

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "data" / "sn22"
ORACLE_FIXTURE = REPO / "tests" / "data" / "oracle"
REAL_FIXTURE = REPO / "tests" / "data" / "real_kp32"
"""Six real frames (held-out clips) of "soccer-field-localization" v9 by adzuki on Roboflow Universe, CC BY 4.0."""
OUT = REPO / "out" / "demo"
DEMO_SEED = 20261213
"""Synthetic frames of the demo: a seed never used in training."""
"""The shipped fixture: 14 real SN22 annotations, the NBJW cameras of 12 of them, the official per-image values."""


def main() -> int:
    from rich.console import Console

    from pitchcal.evaluate import evaluate_folder
    from pitchcal.evaluate.report import print_summary

    console = Console()
    if not (FIXTURE / "gt").is_dir():
        console.print(
            f"[red]the demo fixture is missing: {FIXTURE}[/red] (run from a clone of the repository)"
        )
        return 1
    t0 = time.perf_counter()
    summary, records = evaluate_folder(FIXTURE / "gt", FIXTURE / "nbjw")
    elapsed = time.perf_counter() - t0
    print_summary(summary, "pitchcal demo: SoccerNet camera metric, NBJW cameras on the shipped SN22 fixture")
    official = {r["id"]: r for r in read_jsonl(FIXTURE / "nbjw_per_image.jsonl", bad_lines="raise")}
    deviation, agree = 0.0, 0
    for rec in records:
        ref = official.get(rec.id, {})
        if rec.result is None:
            agree += "acc@5" not in ref  # missing on both sides
            continue
        mine = rec.result.to_record()
        dev = max(abs(mine[f"acc@{t}"] - ref[f"acc@{t}"]) for t in (5, 10, 20) if f"acc@{t}" in ref)
        deviation = max(deviation, dev)
        agree += dev < 1e-9
    console.print(
        f"\nWhat it did: read {summary.frames} real SoccerNet-2022 annotations and {summary.predicted} NBJW "
        f"camera files from {FIXTURE}, projected each camera's pitch markings with the official sampling and "
        f"clipping, scored every class at 5, 10 and 20 px (with the left/right mirror test) and aggregated as the "
        f"official evaluator does, in {1e3 * elapsed:.0f} ms.\n"
        f"Per-image accuracies agree with the official evaluator's on {agree} of {len(records)} frames "
        f"(max deviation {deviation:.1e}).\n"
        "Full dev set: .venv/bin/pitchcal evaluate --gt ../shared/data/sn22-dev/gt --pred ../shared/data/sn22-dev/nbjw"
    )
    ok = agree == len(records)
    ok &= _oracle_step(console)
    ok &= _images_step(console)
    ok &= _real_step(console)
    return 0 if ok else 1


def _run_cli(args: list[str]) -> None:
    """Run a ``pitchcal`` command as a user would (its own process, its own output)."""
    import subprocess

    subprocess.run([sys.executable, "-m", "pitchcal", *args], check=True)


def _oracle_step(console: object) -> bool:
    from rich.console import Console

    from pitchcal.evaluate import evaluate_folder
    from pitchcal.evaluate.report import print_summary

    assert isinstance(console, Console)
    out = OUT / "oracle"
    t0 = time.perf_counter()
    _run_cli(
        [
            "calibrate-annotations",
            "--annotations",
            str(ORACLE_FIXTURE),
            "--out",
            str(out),
            "--lines",
            "--workers",
            "1",
        ]
    )
    summary, _ = evaluate_folder(ORACLE_FIXTURE, out)
    print_summary(
        summary, "pitchcal demo: oracle calibration (derived keypoints + annotated lines) of 20 real frames"
    )
    console.print(
        f"\nWhat it did: derived the 57 keypoints and 23 lines of {summary.frames} real SoccerNet annotations, "
        f"calibrated each frame with the iterative voter, line fusion and the joint refinement with radial k1, "
        f"wrote the cameras to {out} and scored them: Score {summary.score or 0.0:.3f} in {time.perf_counter() - t0:.1f} s.\n"
    )
    return summary.predicted > 0


def _images_step(console: object) -> bool:
    from rich.console import Console
    from rich.table import Table

    from pitchcal.evaluate import evaluate_folder
    from pitchcal.pipeline import default_weights

    assert isinstance(console, Console)
    if default_weights("keypoints") is None:
        console.print(
            "[yellow]no embedded default model in this checkout: skipping the images-to-cameras step[/yellow]"
        )
        return True
    frames, cams = OUT / "synth", OUT / "cameras"
    t0 = time.perf_counter()
    _run_cli(["synth", "--n", "6", "--out", str(frames), "--seed", str(DEMO_SEED)])
    _run_cli(["calibrate", str(frames), "--out", str(cams), "--overlay"])
    summary, records = evaluate_folder(frames, cams)
    table = Table(title="pitchcal demo: synthetic frames -> cameras with the embedded default model")
    for col in ("frame", "camera", "Acc@5", "Acc@10"):
        table.add_column(col, justify="right")
    for rec in records:
        if rec.result is None:
            table.add_row(rec.id, "none", "-", "-")
        else:
            r = rec.result.to_record()
            table.add_row(rec.id, "found", f"{r['acc@5']:.3f}", f"{r['acc@10']:.3f}")
    console.print(table)
    acc5 = summary.accuracy.get(5.0)
    console.print(
        f"What it did: rendered {summary.frames} synthetic broadcast frames (seed {DEMO_SEED}) to {frames}, ran the "
        f"default keypoint model and the calibration engine on the images, wrote camera_<id>.json, overlays and "
        f"minimaps to {cams}, and scored the cameras against the frames' ground-truth annotations: completeness "
        f"{summary.completeness:.3f}, Score {summary.score or 0.0:.3f}"
        + (f" (Acc@5 {acc5:.3f})" if acc5 is not None else "")
        + f", in {time.perf_counter() - t0:.1f} s."
    )
    return True


def _real_step(console: object, out: Path = OUT / "real") -> bool:
    from rich.console import Console
    from rich.table import Table

    from pitchcal.datasets.kp32 import read_labels
    from pitchcal.evaluate.point_metric import evaluate_points
    from pitchcal.pipeline import default_weights

    assert isinstance(console, Console)
    if default_weights("keypoints") is None:
        return True
    frames, cams = out / "frames", out
    t0 = time.perf_counter()
    _run_cli(["import-keypoints", str(REAL_FIXTURE), "--out", str(frames), "--no-progress"])
    labels = read_labels(frames / "labels.jsonl")
    _run_cli(["calibrate", str(frames), "--out", str(cams), "--overlay"])
    summary, rows = evaluate_points(labels, cams)
    table = Table(title="pitchcal demo: real broadcast frames -> cameras, against hand-labelled points")
    for col in ("frame", "clip", "labels", "camera", "median px", "max px"):
        table.add_column(col, justify="right")
    for rec, row in zip(labels, rows, strict=True):
        found = row["predicted"]
        table.add_row(
            row["id"][:24], str(rec.get("clip")), str(len(rec["points"])), "found" if found else "none",
            f"{row['median_px']:.1f}" if found else "-", f"{row['max_px']:.1f}" if found else "-",
        )  # fmt: skip
    console.print(table)
    console.print(
        f"What it did: imported {len(labels)} real broadcast frames with hand-labelled pitch keypoints "
        f"({REAL_FIXTURE}; CC BY 4.0, 'soccer-field-localization' v9 by adzuki on Roboflow Universe) to 960x540, "
        f"calibrated them with the default model as `pitchcal calibrate` does, and projected every labelled "
        f"point's pitch position with the found camera: completeness {summary['completeness']:.3f}, "
        f"labelled points within 5 px {summary['pck@5']:.3f}, frames with every point within 10 px "
        f"{summary['all@10']:.3f}, median {summary['median_px']:.2f} px, in {time.perf_counter() - t0:.1f} s. "
        f"Overlays: {cams}. Held-out clips of the whole set: bench/real_frames.py (bench/results/real.md)."
    )
    return summary["predicted"] > 0


if __name__ == "__main__":
    sys.exit(main())
