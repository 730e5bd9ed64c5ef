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

    from pitchcal.datasets.kp32 import read_labels
    from pitchcal.evaluate import evaluate_camera
    from pitchcal.evaluate.point_metric import frame_distances, summarise
    from pitchcal.pipeline import Calibrator
    from pitchcal.pipeline.images import read_image
    from pitchcal.synth import render_frame

    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights)
    plain = Calibrator(args.weights, use_lines=False)
    if not cal.shared_lines and cal.detector.line_net is None:
        print("these weights have no line head and no line model is shipped: nothing to compare")
        return 0
    lines_out = [f"weights: {cal.weights_keypoints} (line head: {cal.shared_lines})", ""]
    images: list[np.ndarray] = []

    def both(img: np.ndarray):  # type: ignore[no-untyped-def]
        if len(images) < args.speed:  # kept for the timing pass
            images.append(img)
        r = cal.calibrate(img)
        k = plain.calibrate_keypoints(img, r.keypoints) if r.keypoints is not None else r
        return k, r, len(r.lines)

    if (args.data / args.split / "labels.jsonl").is_file():
        labels = read_labels(args.data / args.split / "labels.jsonl")
        rows: dict[str, list[dict]] = {"keypoints only (--no-lines)": [], "keypoints + lines (default)": []}
        used = []

        def row(camera, rec):  # type: ignore[no-untyped-def]
            if camera is None:
                return {"predicted": False, "distances": []}
            return {"predicted": True, "distances": frame_distances(camera, rec)}

        for rec in labels:
            img = read_image(str(args.data / args.split / f"{rec['id']}.jpg"))
            k, r, n = both(img)
            used.append(n)
            for name, res in zip(rows, (k, r), strict=True):
                rows[name].append(row(res.camera, rec))
        keys = ("completeness", "pck@5", "pck@10", "all@10", "median_px")
        lines_out += [
            f"real frames ({args.split}, {len(labels)}; lines used per frame: median {np.median(used):.0f}): | "
            + " | ".join(keys) + " |",
            "|---" * (len(keys) + 1) + "|",
        ]  # fmt: skip
        for name, rs in rows.items():
            s = summarise(rs, (5, 10))
            lines_out.append(f"| {name} | " + " | ".join(f"{s[k]:.3f}" for k in keys) + " |")
        lines_out.append("")
    if args.synthetic:
        acc: dict[str, list[float]] = {"keypoints only (--no-lines)": [], "keypoints + lines (default)": []}
        for i in range(args.synthetic):
            f = render_frame(args.seed, i)
            k, r, _ = both(f.image)
            for name, res in zip(acc, (k, r), strict=True):
                if res.camera is not None:
                    acc[name].append(float(evaluate_camera(res.camera, f.annotation, (960, 540), (5.0,)).accuracy[0]))
        lines_out += [f"synthetic frames (seed {args.seed}, {args.synthetic}): | Score | Acc@5 | completeness |",
                      "|---|---|---|---|"]  # fmt: skip
        for name, a in acc.items():
            comp = len(a) / args.synthetic
            lines_out.append(f"| {name} | {comp * np.mean(a):.4f} | {np.mean(a):.4f} | {comp:.3f} |")
        lines_out.append("")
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
