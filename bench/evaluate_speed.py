"""Speed of the SoccerNet camera evaluator: the whole CLI run (start-up included) and the in-process evaluator.

The dev set (400 annotations, 394 NBJW cameras) is replicated under fresh ids in a temporary folder up to
``--frames`` GT frames, then ``pitchcal evaluate`` runs on it as a subprocess, timed from launch to exit. The
official evaluator costs about 0.1 s of CPU per frame; the issue asks for >= 50x faster, i.e. <= 2 ms per frame
for the whole CLI run over 1,000 frames.

    .venv/bin/python bench/evaluate_speed.py [--data ../shared/data] [--frames 1000] [--repeat 3]

Prints the figures and writes them to ``bench/results/evaluate_speed.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pitchcal._io import atomic_write

ROOT = Path(__file__).resolve().parents[1]
OFFICIAL_S_PER_FRAME = 0.1  # the figure for the official code (CPU seconds per frame)


def replicate(dev: Path, out: Path, frames: int) -> int:
    """Copy the dev GT and NBJW cameras under new ids (``r<k>_<id>``) until ``frames`` GT files exist."""
    (out / "gt").mkdir(parents=True)
    (out / "pred").mkdir()
    gts = sorted((dev / "gt").glob("*.json"))
    n = 0
    k = 0
    while n < frames:
        for g in gts:
            if n >= frames:
                break
            new = f"r{k}_{g.stem}"
            shutil.copyfile(g, out / "gt" / f"{new}.json")
            cam = dev / "nbjw" / f"camera_{g.stem}.json"
            if cam.exists():
                shutil.copyfile(cam, out / "pred" / f"camera_{new}.json")
            n += 1
        k += 1
    return n


def cli_command() -> list[str]:
    exe = Path(sys.executable).with_name("pitchcal")
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-m", "pitchcal"]


def time_cli(folder: Path, workers: int | None, repeat: int) -> tuple[list[float], list[float], dict]:
    cmd = [*cli_command(), "evaluate", "--gt", str(folder / "gt"), "--pred", str(folder / "pred")]
    cmd += ["--json", str(folder / "out.json"), "--no-progress"]
    if workers:
        cmd += ["--workers", str(workers)]
    walls, cpus = [], []
    for _ in range(repeat):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
    return walls, cpus, json.loads((folder / "out.json").read_text())


def time_startup(repeat: int) -> float:
    """Best wall time of ``python -m pitchcal --help``: what a user waits for before any command runs."""
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pitchcal", "--help"], check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - t0)
    return min(walls)


def time_in_process(dev: Path) -> tuple[float, float, int]:
    """Per-frame wall time of the evaluator in this process (read + parse + project + score), best of 2 passes."""
    from pitchcal.evaluate import DEFAULT_THRESHOLDS, evaluate_sources, find_ground_truth, find_predictions

    gt, ids = find_ground_truth(dev / "gt")
    pred, preds = find_predictions(dev / "nbjw")
    ids = [i for i in ids if i in preds]
    best_mean, per_frame = float("inf"), []
    for _ in range(2):
        times = []
        for i in ids:
            t0 = time.perf_counter()
            evaluate_sources(gt, i, pred, preds[i], (960, 540), DEFAULT_THRESHOLDS)
            times.append(time.perf_counter() - t0)
        if statistics.mean(times) < best_mean:
            best_mean, per_frame = statistics.mean(times), times
    return best_mean, statistics.median(per_frame), len(ids)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data", help="shared data folder")
    ap.add_argument("--frames", type=int, default=1000, help="GT frames of the CLI run")
    ap.add_argument("--repeat", type=int, default=3, help="CLI runs (the best and median are reported)")
    ap.add_argument(
        "--workers", type=int, default=0, help="--workers of the CLI (0 = its default, all cores)"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "evaluate_speed.md")
    args = ap.parse_args()
    dev = args.data / "sn22-dev"
    if not (dev / "gt").is_dir():
        sys.exit(f"no dev set at {dev}")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        n = replicate(dev, folder, args.frames)
        walls, cpus, summary = time_cli(folder, args.workers or None, args.repeat)
    startup = time_startup(3)
    mean_s, median_s, n_in = time_in_process(dev)
    best, med = min(walls), statistics.median(walls)
    lines = [
        "# Evaluator speed (`bench/evaluate_speed.py`)",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {cores} core(s) available, load average "
        f"{load:.2f} at the start (the cores are shared), Python {platform.python_version()}.",
        "",
        "| figure | value |",
        "|---|---|",
        f"| whole CLI run, {n} GT frames ({summary['predicted']} predicted), start-up included, best of "
        f"{len(walls)} | {best:.3f} s = **{1e3 * best / n:.3f} ms/frame** ({n / best:.0f} frames/s) |",
        f"| same, median of {len(walls)} | {med:.3f} s = {1e3 * med / n:.3f} ms/frame ({n / med:.0f} frames/s) |",
        f"| CPU time of the CLI run (user + sys, all its processes), least of {len(cpus)} | {min(cpus):.3f} s = "
        f"{1e3 * min(cpus) / n:.3f} ms/frame |",
        f"| speed-up vs the official ~{OFFICIAL_S_PER_FRAME} s/frame (best run) | "
        f"{OFFICIAL_S_PER_FRAME * n / best:.0f}x (the issue asks >= 50x) |",
        f"| start-up: `python -m pitchcal --help` (Python, the command line, its help) | {1e3 * startup:.0f} ms |",
        f"| in-process evaluator, one frame at a time (`evaluate_sources`: read, parse, project, score; {n_in} frames, 1 core) | "
        f"mean {1e3 * mean_s:.3f} ms, median {1e3 * median_s:.3f} ms |",
        "",
        f"CLI workers: {args.workers or 'default (all cores)'}. The replicated set (copies of the dev files, cut "
        f"at {n} frames) scores Acc@5 {summary['acc@5']:.7f}, completeness {summary['completeness']}.",
        "Wall times depend on what else runs on the shared cores (see the load average); the CPU time does less.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)


if __name__ == "__main__":
    main()
