"""`pitchcal video` throughput: decode, models, calibration, stabilisation, on a synthetic sequence.

    .venv/bin/python bench/video_speed.py [--seed 880101] [--shots 2] [--batch 8] [--every 1] [--threads N] [--workers 1]
        [--weights-keypoints F] [--device cpu] [--out /tmp/pitchcal-vspeed]

Renders the sequence once (not timed), then runs :func:`pitchcal.video.process_video` with the default
Calibrator from scratch and prints frames/s overall and the stabiliser's own time.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=880101)
    ap.add_argument("--shots", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--weights-keypoints", default=None)
    ap.add_argument("--weights-lines", default=None)
    ap.add_argument("--out", type=Path, default=Path("/tmp/pitchcal-vspeed"))
    ap.add_argument("--threads", type=int, default=0, help="model threads (0: the CPUs this process may use)")
    ap.add_argument("--workers", type=int, default=1, help="as `pitchcal video --workers N`")
    args = ap.parse_args()

    import numpy as np

    from pitchcal.pipeline import Calibrator
    from pitchcal.players.jobs import detector_for
    from pitchcal.run import pipeline_threads
    from pitchcal.synth.sequence import SequenceConfig, write_sequence
    from pitchcal.video import FrameCalibration, process_video, stabilise

    seq = args.out / f"seq{args.seed}_{args.shots}shots"
    if not (seq / "sequence.json").exists():
        write_sequence(
            seq, args.seed, SequenceConfig(shots=args.shots, shot_seconds=(2.0, 3.0), annotations=False)
        )
    run = args.out / "run"
    shutil.rmtree(run, ignore_errors=True)
    cal = Calibrator(args.weights_keypoints, args.weights_lines, device=args.device, threads=args.threads or None)
    detect, key = detector_for(cal, args.workers)
    threads = pipeline_threads(args.workers, args.batch)  # as `pitchcal video --workers`
    t0 = time.perf_counter()
    s = process_video(seq / "sequence.mp4", run, detect, every=args.every, batch=args.batch, run_key=key,
                      workers=threads)  # fmt: skip
    wall = time.perf_counter() - t0
    # the stabiliser alone, on the raw results just written
    from pitchcal._io import read_jsonl

    recs = [r for r in read_jsonl(run / "raw.jsonl") if "meta" not in r]  # the frames, not the head line
    res = [FrameCalibration.from_record(r) for r in recs]
    sig = np.array([r["signature"] for r in recs])
    t1 = time.perf_counter()
    stabilise(res, sig, tuple(s.image_wh))
    stab = time.perf_counter() - t1
    import torch

    print(
        f"torch threads {torch.get_num_threads()}, load average {os.getloadavg()[0]:.1f}: "
        f"{s.frames_processed} frames {s.image_wh[0]}x{s.image_wh[1]} (every {args.every}, batch {args.batch}, workers {args.workers}): "
        f"{s.frames_processed / wall:.2f} frames/s end to end ({1000 * wall / s.frames_processed:.0f} ms/frame); "
        f"stabiliser {1000 * stab / s.frames_processed:.1f} ms/frame; per-frame cameras {s.with_camera_per_frame}, "
        f"after stabilising {s.with_camera} ({s.filled} filled), {len(s.shots)} shots"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
