"""``python -m pitchcal.demo`` (what ``make demo`` runs): the main job available so far, on data the repo ships.

For now: score the shipped NBJW fixture cameras (``tests/data/sn22/nbjw``) against their real SoccerNet
annotations (``tests/data/sn22/gt``) with the SoccerNet camera metric, print the table, and check every
per-image value against the official evaluator's (``tests/data/sn22/nbjw_per_image.jsonl``).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

FIXTURE = Path(__file__).resolve().parents[2] / "tests" / "data" / "sn22"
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
    return 0 if agree == len(records) else 1


if __name__ == "__main__":
    sys.exit(main())
