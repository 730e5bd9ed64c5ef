"""`pitchcal video --engine ray` throughput: frames/s of 1 vs 2 Ray workers over synthetic sequences.

    .venv/bin/python bench/ray_speed.py [--sequences 4] [--seconds 2] [--every 1] [--workers 1 2] [--rounds 1]
        [--address ADDR] [--out /tmp/pitchcal-ray] [--markdown bench/results/ray.md]

Renders the sequences once (not timed; seeds 770001..), starts one Ray (local, with as many CPUs as the most
workers asked, or the cluster at ``--address``; its start is not timed), then for each worker count runs one task
per video (:func:`pitchcal.run.ray_map`, what ``pitchcal video --engine ray`` does: each worker loads the default
model once, single-threaded torch, then calibrates and stabilises whole videos) from scratch, and prints frames/s
end to end (actor start and model loading included) and the ratio to the first count. Each video is a task, so
4 videos on 2 workers are 2 rounds: the ratio can reach 2 only when the videos are about as long.
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit, speed_rows  # noqa: E402


def _timed_task(state: object, task: tuple) -> tuple:
    """A video task and the CPU seconds its worker spent on it (the CPU the machine granted it)."""
    from pitchcal.players.jobs import video_task

    t0 = time.process_time()
    r = video_task(state, task)  # type: ignore[arg-type]
    return r, time.process_time() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequences", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=2.0, help="length of each sequence (one shot)")
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=1, help="runs of each worker count, interleaved (median)")
    ap.add_argument("--address", default=None, help="a Ray cluster (default: a local Ray on this machine)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pitchcal-ray"))
    ap.add_argument("--markdown", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()

    from pitchcal.pipeline import Calibrator
    from pitchcal.pipeline.runs import calibrator_spec
    from pitchcal.players.jobs import detector_state
    from pitchcal.run import EngineError, ray_init, ray_map
    from pitchcal.synth.sequence import SequenceConfig, write_sequence
    from pitchcal.video import VideoConfig

    try:
        ray_init(args.address, num_cpus=None if args.address else max(args.workers))
    except EngineError as e:
        print(f"error: {e}")
        return 2
    seqs = []
    cfg = SequenceConfig(shots=1, shot_seconds=(args.seconds, args.seconds), annotations=False)
    for k in range(args.sequences):
        seq = args.out / f"seq{770001 + k}_{args.seconds:g}s"
        if not (seq / "sequence.json").exists():
            write_sequence(seq, 770001 + k, cfg)
        seqs.append(seq / "sequence.mp4")
    load = os.getloadavg()
    opts = {"every": args.every, "batch": args.batch, "overlay": False, "config": VideoConfig()}
    runs_by_w: dict[int, list[tuple[int, float, int, tuple[float, ...], float]]] = {w: [] for w in args.workers}
    for _ in range(args.rounds):  # worker counts interleaved, so a change of the machine's load hits both
        for w in args.workers:
            runs = args.out / f"run{w}"
            shutil.rmtree(runs, ignore_errors=True)
            tasks = [(str(s), str(runs / s.parent.name), opts) for s in seqs]
            setup = functools.partial(detector_state, calibrator_spec(Calibrator()))
            before = os.getloadavg()
            t0 = time.perf_counter()
            timed = list(ray_map(_timed_task, tasks, setup, workers=w))
            wall = time.perf_counter() - t0
            results = [r for r, _ in timed]
            frames = sum(r[1]["frames_processed"] for r in results if r[1] is not None)
            cams = sum(r[1]["with_camera"] for r in results if r[1] is not None)
            runs_by_w[w].append((frames, wall, cams, before, sum(c for _, c in timed) / wall))
    speeds = speed_rows({w: [(r[0], r[1]) for r in rs] for w, rs in runs_by_w.items()})
    lines = [
        "# `pitchcal video --engine ray`: 1 vs 2 Ray workers (`bench/ray_speed.py`)",
        "",
        f"{len(seqs)} synthetic sequences of {args.seconds:g} s (960x540, 25 fps, one shot each; every "
        f"{args.every}), one task per video, the default model with the flip test, one torch thread per worker; "
        f"frames/s end to end (actor start and model loading included, Ray's own start not). "
        f"Machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} / {load[1]:.2f} before the runs.",
        "",
        "| Ray workers | frames | seconds (median run) | frames/s (median) | ratio | each run's frames/s | "
        "cameras after stabilising | load average before a run (max) | CPUs the tasks got (CPU s / wall s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (w, frames, wall, fps, ratio, each), rs in zip(speeds, runs_by_w.values(), strict=True):
        cams, ld, cpu = rs[0][2], max(r[3][0] for r in rs), ", ".join(f"{r[4]:.2f}" for r in rs)
        lines.append(f"| {w} | {frames} | {wall:.1f} | {fps:.2f} | {ratio:.2f}x | {each} | {cams} | {ld:.2f} | {cpu} |")
    lines.append("")
    lines.append(f"load average after the runs: {os.getloadavg()[0]:.2f}")
    autogroup = Path("/proc/sys/kernel/sched_autogroup_enabled")
    if autogroup.exists() and autogroup.read_text().strip() == "1":
        lines.append(
            "This kernel shares the CPUs between process groups (autogroup scheduling, sched_autogroup_enabled = 1), "
            "not processes: while other process groups keep the CPUs busy, more workers in this one get no more CPU "
            "in all (the last column), so the ratio measures the machine's load as much as the engine."
        )
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
