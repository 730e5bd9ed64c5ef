"""`pitchcal calibrate --workers N` throughput: frames/s of the pipelined run against one worker, same files.

    .venv/bin/python bench/workers_speed.py [--frames 32] [--batch 4] [--workers 1 2 3] [--rounds 1] [--threads N]
        [--out /tmp/pitchcal-workers] [--markdown bench/results/workers.md]

Writes ``--frames`` synthetic 960x540 frames (seed 990001) as PNGs (not timed), then runs
:func:`pitchcal.pipeline.folder.calibrate_folder` (what ``pitchcal calibrate DIR --out OUT --workers N`` runs, the
default model and settings) once per worker count into a fresh folder, and prints frames/s, the ratio to the
first count, the stages' own times per frame from one worker's results (model; calibration + image refinement),
the bound they set (the slowest stage alone), and whether results.jsonl (but its timings) and the cameras are the
same as the first count's.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit, speed_rows  # noqa: E402
from pitchcal._io import read_jsonl  # noqa: E402


def _files(out: Path) -> tuple[list[dict], dict[str, bytes]]:
    recs = read_jsonl(out / "results.jsonl", bad_lines="raise")
    for r in recs:
        r.pop("timings", None)
    cams = {p.name: p.read_bytes() for p in sorted(out.glob("camera_*.json"))}
    return recs, cams


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=32)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--rounds", type=int, default=1, help="runs of each worker count, interleaved (median)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pitchcal-workers"))
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import cv2
    import numpy as np
    import torch

    from pitchcal.pipeline import Calibrator
    from pitchcal.pipeline.folder import calibrate_folder as run_calibrate
    from pitchcal.pipeline.folder import collect_inputs
    from pitchcal.synth import render_frame

    if args.threads:
        torch.set_num_threads(args.threads)
    imgs = args.out / f"frames{args.frames}"
    if len(list(imgs.glob("*.png"))) != args.frames:
        imgs.mkdir(parents=True, exist_ok=True)
        for i in range(args.frames):
            cv2.imwrite(str(imgs / f"{i:05d}.png"), render_frame(990001, i).image)
    items = collect_inputs([imgs])
    cal = Calibrator()
    cal.calibrate_batch([next(iter(items.values()))])  # warm-up (the ONNX export, caches)
    load = os.getloadavg()
    first = None
    stages = ""
    runs: dict[int, list[tuple[int, float, int, str]]] = {w: [] for w in args.workers}
    for _ in range(args.rounds):  # worker counts interleaved, so a change of the machine's load hits all
        for w in args.workers:
            out = args.out / f"run{w}"
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            s = run_calibrate(items, out, cal, batch=args.batch, quiet=True, workers=w)
            wall = time.perf_counter() - t0
            files = _files(out)
            same = "(reference)" if first is None else ("yes" if files == first else "**no**")
            if first is None:
                first = files
                t = [r["timings"] for r in read_jsonl(out / "results.jsonl", bad_lines="raise")]
                model = 1000 * float(np.mean([x.get("model", 0.0) for x in t]))
                solve = 1000 * float(np.mean([x.get("calibrate", 0.0) + x.get("refine_image", 0.0) for x in t]))
                stages = (
                    f"The first run's stages: model {model:.0f} ms/frame, calibration + image refinement "
                    f"{solve:.0f} ms/frame; the slowest stage alone allows {1000 / max(model, solve):.2f} frames/s "
                    "(at that run's load)."
                )
            runs[w].append((s["processed_now"], wall, s["found"], same))
    speeds = speed_rows({w: [(n, wall) for n, wall, _, _ in rs] for w, rs in runs.items()})
    lines = [
        "# `pitchcal calibrate --workers N` (`bench/workers_speed.py`)",
        "",
        f"{args.frames} synthetic frames 960x540 (seed 990001, PNG), batch {args.batch}, the default model and "
        f"settings (backend {cal.backend}, flip test, image refinement), torch threads {torch.get_num_threads()}; "
        f"machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} / {load[1]:.2f} before the runs.",
        "",
        "| workers | frames | seconds (median run) | frames/s (median) | ratio | each run's frames/s | cameras | "
        "same files as the first |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (w, n, wall, fps, ratio, each), rs in zip(speeds, runs.values(), strict=True):
        found = rs[0][2]
        same = "(reference)" if w == args.workers[0] else ("yes" if all(r[3] == "yes" for r in rs) else "**no**")
        lines.append(f"| {w} | {n} | {wall:.1f} | {fps:.2f} | {ratio:.2f}x | {each} | {found} | {same} |")
    lines += ["", stages, f"load average after the runs: {os.getloadavg()[0]:.2f}"]
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
