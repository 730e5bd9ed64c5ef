"""Compare training runs from their ``history.jsonl`` at equal steps and at equal elapsed minutes.

    .venv/bin/python bench/compare_runs.py runs/cont runs/lite0 --names hrnet_w18_small,lite0_imagenet

Prints two markdown tables (what bench/results/backbones.md holds): per run, the validation metrics of the
epoch at (or last before) each step count / minute mark: L2 median (px, 960x540 frames), recall, precision at
the run's confidence threshold, and the camera Score (completeness x Acc@5) of the latest epoch where it was
computed (``val_score_every``), with that epoch's step in brackets.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from pitchcal._io import read_jsonl


def _history(run: Path) -> list[dict]:
    return read_jsonl(run / "history.jsonl", bad_lines="raise")


def _at(history: list[dict], key: str, limit: float) -> dict | None:
    """The last epoch with ``key`` <= limit; None if the run has not got that far (or has no such epoch)."""
    rows = [h for h in history if h[key] <= limit]
    if not rows or history[-1][key] < limit:
        return None
    return rows[-1]


def _fmt(x: float | None, digits: int) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _cells(history: list[dict], row: dict | None) -> list[str]:
    if row is None:
        return ["-"] * 6
    scored = [h for h in history if h["epoch"] <= row["epoch"] and h.get("val_score") is not None]
    score = f"{scored[-1]['val_score']:.3f} ({scored[-1]['step']})" if scored else "-"
    return [
        str(row["step"]),
        _fmt(row["elapsed_s"] / 60, 1),
        _fmt(row.get("val_l2_median"), 2),
        _fmt(row.get("val_recall"), 3),
        _fmt(row.get("val_precision"), 3),
        score,
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders with history.jsonl")
    ap.add_argument("--names", default="", help="comma-separated display names")
    ap.add_argument("--steps", default="150,300,450,600,750,900,1050,1200", help="step marks")
    ap.add_argument("--minutes", default="20,30,40,50,60,70,80", help="elapsed-minute marks")
    args = ap.parse_args()
    names = args.names.split(",") if args.names else [r.name for r in args.runs]
    hist = {n: _history(r) for n, r in zip(names, args.runs, strict=True)}
    header = "| run | step | min | L2 median px | recall | precision | Score (at step) |"
    rule = "|---|---:|---:|---:|---:|---:|---:|"
    for key, marks, unit in (("step", args.steps, "steps"), ("elapsed_s", args.minutes, "minutes")):
        print(f"\n### At equal {unit}\n")
        print(header)
        print(rule)
        for mark in (float(m) for m in marks.split(",")):
            limit = mark if key == "step" else 60 * mark
            for n, h in hist.items():
                row = _at(h, key, limit)
                label = f"{n} @ {mark:g} {unit}"
                print("| " + " | ".join([label, *_cells(h, row)]) + " |")


if __name__ == "__main__":
    main()
