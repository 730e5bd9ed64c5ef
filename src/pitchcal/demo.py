"""``python -m pitchcal.demo`` (what ``make demo`` runs): the main jobs, on data the repo ships or makes.

1. The metric: score the shipped NBJW fixture cameras (``tests/data/sn22/nbjw``) against their real SoccerNet
   annotations (``tests/data/sn22/gt``), and check every per-image value against the official evaluator's.
2. The calibration engine: calibrate the shipped real annotations (``tests/data/oracle``) from their derived
   keypoints and annotated lines (oracle mode) and score the cameras.
3. Images to cameras: render a few synthetic broadcast frames (a seed never used in training), calibrate them with
   the embedded default model, print each frame's result and the Score against their ground truth, and write the
   overlays and minimaps to ``out/demo/``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "data" / "sn22"
ORACLE_FIXTURE = REPO / "tests" / "data" / "oracle"
OUT = REPO / "out" / "demo"
DEMO_SEED = 20261213
"""Synthetic frames of the demo: a seed never used in training."""
"""The shipped fixture: 14 real SN22 annotations, the NBJW cameras of 12 of them, the official per-image values."""


def main() -> int:
    from rich.console import Console

    from pitchcal.cli.evaluate_cmd import print_summary
    from pitchcal.evaluate import evaluate_folder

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
    official = {
        r["id"]: r
        for r in (json.loads(line) for line in (FIXTURE / "nbjw_per_image.jsonl").read_text().splitlines())
    }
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
    return 0 if ok else 1


def _run_cli(args: list[str]) -> None:
    from pitchcal.cli import app

    app(args, standalone_mode=False)


def _oracle_step(console: object) -> bool:
    from rich.console import Console

    from pitchcal.cli.evaluate_cmd import print_summary
    from pitchcal.evaluate import evaluate_folder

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
    from pitchcal.inference import default_weights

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


if __name__ == "__main__":
    sys.exit(main())
