"""torch vs ONNX Runtime for the embedded keypoint model on this CPU, measured in one run.

    .venv/bin/python bench/onnx_speed.py [--threads 2] [--batch 4] [--frames 24] [--weights-keypoints F]

Prints the model's ms per image (batched, input 480x270, no flip test) for each backend, their ratio, the largest
heatmap difference, and end-to-end frames/s of ``Calibrator`` (flip test, calibration and image refinement
included) with each backend on synthetic 960x540 frames of a held-out seed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--weights-keypoints", default=None)
    args = ap.parse_args()

    import cv2
    import numpy as np
    import torch

    from pitchcal.models.checkpoint import load_model
    from pitchcal.models.onnx_backend import OnnxModel, export_onnx
    from pitchcal.pipeline import Calibrator, default_weights
    from pitchcal.synth import render_frame

    torch.set_num_threads(args.threads)
    weights = Path(args.weights_keypoints) if args.weights_keypoints else default_weights("keypoints")
    assert weights is not None
    model, _, meta = load_model(weights, "cpu")
    w, h = meta["input_wh"]
    frames = [render_frame(990001, i).image for i in range(args.frames)]
    x = torch.stack([
        torch.from_numpy(cv2.cvtColor(cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB))
        .permute(2, 0, 1).float() / 255 for f in frames[: args.batch]
    ])  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = export_onnx(weights, Path(tmp) / "kp.onnx")
        print(f"export: {time.perf_counter() - t0:.1f} s, {path.stat().st_size / 1e6:.1f} MB")
        runner = OnnxModel(path, args.threads)
        results = {}
        with torch.inference_mode():
            ref = model(x)
            for name, fn in (("torch", lambda: model(x)), ("onnx", lambda: runner(x))):
                fn()
                times = []
                for _ in range(args.repeats):
                    t = time.perf_counter()
                    fn()
                    times.append((time.perf_counter() - t) / len(x))
                results[name] = 1e3 * float(np.median(times))
        diff = float((runner(x) - ref).abs().max())
    print(f"model, batch {args.batch}, {args.threads} threads: torch {results['torch']:.1f} ms/image, onnx "
          f"{results['onnx']:.1f} ms/image ({results['torch'] / results['onnx']:.2f}x); max heatmap diff {diff:.1e}")  # fmt: skip
    for backend in ("torch", "onnx"):
        cal = Calibrator(weights, backend=backend)
        cal.calibrate_batch(frames[:1])
        t = time.perf_counter()
        for k in range(0, len(frames), args.batch):
            cal.calibrate_batch(frames[k : k + args.batch])
        fps = len(frames) / (time.perf_counter() - t)
        print(f"Calibrator end to end ({backend}, flip test, image refinement): {fps:.2f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
