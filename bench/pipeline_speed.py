"""Image -> camera on held-out synthetic frames: ms per frame (models, calibration) and the metric.

    .venv/bin/python bench/pipeline_speed.py [--frames 20] [--batch 4] [--seed 990001] [--device cpu]
        [--weights-keypoints F --weights-lines F] [--threads N] [--no-flip-test]

Frames are rendered at 960x540 from a seed never used in training (render time is not counted). Prints the
wall-clock ms per frame of the models (batched) and of the calibration, frames/s end to end, and Score
(completeness x Acc@5), Acc@5, Acc@10, completeness and the keypoint L2 median (px, peaks >= 0.5).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--seed", type=int, default=990001)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--weights-keypoints", default=None)
    ap.add_argument("--weights-lines", default=None)
    ap.add_argument("--threads", type=int, default=0, help="model threads (0: the CPUs this process may use)")
    ap.add_argument("--precision", default="auto", help="fp32, int8 (the shipped quantised model), fp16 or auto")
    ap.add_argument("--no-flip-test", action="store_true", help="run the models on the image only (no mirror TTA)")
    args = ap.parse_args()

    from pitchcal.evaluate import evaluate_camera, keypoint_errors
    from pitchcal.pipeline import Calibrator
    from pitchcal.synth import render_frame

    cal = Calibrator(
        args.weights_keypoints, args.weights_lines, device=args.device, flip_test=not args.no_flip_test,
        precision=args.precision, threads=args.threads or None,
    )  # fmt: skip
    print(f"weights: {cal.weights_keypoints} (+ lines: {cal.weights_lines}); model input {cal.input_wh}; "
          f"device {cal.device}; backend {cal.backend}, {cal.precision}; flip test {cal.flip_test}; "
          f"{cal.threads} threads")  # fmt: skip
    frames = [render_frame(args.seed, i) for i in range(args.frames)]
    cal.calibrate_batch([frames[0].image])  # warm-up
    t0 = time.perf_counter()
    results = []
    for k in range(0, len(frames), args.batch):
        results += cal.calibrate_batch([f.image for f in frames[k : k + args.batch]])
    wall = time.perf_counter() - t0
    model_ms = 1000 * np.mean([r.timings.get("model", np.nan) for r in results])
    cal_ms = 1000 * np.mean([r.timings.get("calibrate", np.nan) for r in results])
    acc5, acc10, l2 = [], [], []
    for f, r in zip(frames, results, strict=True):
        if r.keypoints is not None:
            e, _, _ = keypoint_errors(f.keypoints, r.keypoints[:, :2], np.nan_to_num(r.keypoints[:, 2]), 0.5)
            l2 += e[np.isfinite(e)].tolist()
        if r.camera is None:
            continue
        ev = evaluate_camera(r.camera, f.annotation, (960, 540), (5.0, 10.0))
        acc5.append(float(ev.accuracy[0]))
        acc10.append(float(ev.accuracy[1]))
    comp = len(acc5) / len(frames)
    reasons: dict[str, int] = {}
    for r in results:
        if r.camera is None:
            reasons[str(r.reason).split(":")[0]] = reasons.get(str(r.reason).split(":")[0], 0) + 1
    print(
        f"{len(frames)} frames 960x540, batch {args.batch}: models {model_ms:.0f} ms/frame, calibration "
        f"{cal_ms:.0f} ms/frame, end to end {1000 * wall / len(frames):.0f} ms/frame ({len(frames) / wall:.2f} frames/s)"
    )
    a5 = float(np.mean(acc5)) if acc5 else 0.0
    a10 = float(np.mean(acc10)) if acc10 else 0.0
    print(
        f"Score {comp * a5:.3f}  Acc@5 {a5:.3f}  Acc@10 {a10:.3f}  completeness {comp:.3f}  "
        f"keypoint L2 median {np.median(l2) if l2 else float('nan'):.2f} px ({len(l2)} points)"
        + (f"  not found: {reasons}" if reasons else "")
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
