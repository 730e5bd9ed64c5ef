"""Keypoints + lines against keypoints only, from one model pass per frame: real held-out clips, synthetic frames,
speed.

    .venv/bin/python bench/lines_effect.py [--weights F] [--data runs/data/real-kp32] [--split valid]
        [--synthetic 200] [--seed 990001] [--threads 2] [--speed 20] [--markdown F]

Each frame goes through ``Calibrator(weights)`` (default: the embedded model; with its line head the keypoints
and lines come from one pass): the default path, with lines. From the same pass's keypoints the keypoint-only
path runs (``Calibrator.calibrate_keypoints`` without lines: exactly ``--no-lines``, whose keypoints are the
same). Prints, for both: on the real frames the labelled-point metric (completeness, pck@5, pck@10, all@10,
median px), on the synthetic frames (a seed never used in training) the SoccerNet Score, Acc@5 and
completeness; and the end-to-end time per frame of ``calibrate()`` with and without lines (``--speed`` frames,
interleaved, the default backend).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402
from _variants import real_frames_table, synthetic_table  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", default=None)
    ap.add_argument("--data", type=Path, default=REPO / "runs" / "data" / "real-kp32")
    ap.add_argument("--split", default="valid")
    ap.add_argument("--synthetic", type=int, default=200)
    ap.add_argument("--seed", type=int, default=990001)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--speed", type=int, default=20)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import torch

    from pitchcal.pipeline import Calibrator

    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights)
    plain = Calibrator(args.weights, use_lines=False)
    if not cal.shared_lines and cal.detector.line_net is None:
        print("these weights have no line head and no line model is shipped: nothing to compare")
        return 0
    lines_out = [f"weights: {cal.weights_keypoints} (line head: {cal.shared_lines})", ""]
    images: list[np.ndarray] = []
    used: list[int] = []
    names = ("keypoints only (--no-lines)", "keypoints + lines (default)")

    def both(img: np.ndarray) -> tuple[object, object]:
        """The keypoint-only camera and the default one of a frame, from one model pass."""
        if len(images) < args.speed:  # kept for the timing pass
            images.append(img)
        r = cal.calibrate(img)
        k = plain.calibrate_keypoints(img, r.keypoints) if r.keypoints is not None else r
        used.append(len(r.lines))
        return k.camera, r.camera

    split = args.data / args.split
    if (split / "labels.jsonl").is_file():
        lines_out += real_frames_table(
            split, names, both, lambda n: f"{args.split}, {n}; lines used per frame: median {np.median(used):.0f}"
        )
    if args.synthetic:
        lines_out += synthetic_table(args.seed, args.synthetic, names, both)
    if args.speed and images:
        t_lines, t_plain = [], []
        for img in images:
            for c, acc_t in ((plain, t_plain), (cal, t_lines)):
                t = time.perf_counter()
                c.calibrate(img)
                acc_t.append(time.perf_counter() - t)
        a, b = 1e3 * np.median(t_plain), 1e3 * np.median(t_lines)
        lines_out.append(
            f"calibrate() per frame, median over {len(t_plain)} frames interleaved ({cal.backend}, {args.threads} "
            f"threads): keypoints only {a:.0f} ms, keypoints + lines {b:.0f} ms: {a / b:.2f}x the keypoint-only "
            "throughput"
        )
    emit(lines_out, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
