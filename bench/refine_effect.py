"""What the marking-pixel refinement does, from one model pass per frame: real held-out clips and synthetic frames.

    .venv/bin/python bench/refine_effect.py [--weights-keypoints F] [--data runs/data/real-kp32] [--split valid]
        [--synthetic 200] [--seed 990001] [--threads 1] [--markdown F]

Each frame goes through ``Calibrator(refine_image=False)`` (model, flip test, calibration); the camera is then
refined against the frame's marking pixels (:func:`pitchcal.evidence.refine_with_image`), and, from the same
keypoints, the default path runs (``Calibrator.calibrate_keypoints``: the refinement, and the image judging the
engine's candidate cameras). Prints, without and with the refinement: on the real frames the labelled-point metric
(completeness, pck@5, pck@10, all@10, median px), on the synthetic frames (a seed never used in training) the
SoccerNet Score, Acc@5 and completeness; and the refinement's cost (ms per frame: marking evidence, refinement
and confidence).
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
    ap.add_argument("--weights-keypoints", default=None)
    ap.add_argument("--data", type=Path, default=REPO / "runs" / "data" / "real-kp32")
    ap.add_argument("--split", default="valid")
    ap.add_argument("--synthetic", type=int, default=200)
    ap.add_argument("--seed", type=int, default=990001)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import torch

    from pitchcal.datasets.kp32 import read_labels
    from pitchcal.evaluate import evaluate_camera
    from pitchcal.evaluate.point_metric import frame_distances, summarise
    from pitchcal.evidence import (
        confidence_features,
        image_confidence,
        marking_evidence,
        refine_with_image,
    )
    from pitchcal.pipeline import Calibrator
    from pitchcal.pipeline.images import read_image
    from pitchcal.synth import render_frame

    torch.set_num_threads(args.threads)
    cal = Calibrator(args.weights_keypoints, refine_image=False)
    default = Calibrator(args.weights_keypoints)
    seen: list[tuple] = []  # (result, image) pairs, timed again after the model passes

    def judged(r, img):  # type: ignore[no-untyped-def]
        return default.calibrate_keypoints(img, r.keypoints).camera

    def refined(r, img):  # type: ignore[no-untyped-def]
        seen.append((r, img))
        out = refine_with_image(r.camera, r.keypoints, img)
        image_confidence(confidence_features(out.features, r.confidence))
        return out.camera

    def cost_pass() -> dict[str, np.ndarray]:
        """Seconds per frame, timed after all model passes (the model's threads, still spinning just after a pass,
        would otherwise be counted: README, 34 ms right after a pass, 29 ms with OMP_WAIT_POLICY=PASSIVE): the
        marking evidence, the refinement + confidence from it, and the default path's image work (evidence,
        judged candidates, refinement), each as wall time and as this process's CPU time (which other jobs on a
        shared machine inflate less)."""
        out: dict[str, list[float]] = {k: [] for k in ("evidence", "refine", "default", "evidence_cpu", "refine_cpu")}
        for r, img in seen:
            t, c = time.perf_counter(), time.process_time()
            ev = marking_evidence(img)
            t1, c1 = time.perf_counter(), time.process_time()
            res = refine_with_image(r.camera, r.keypoints, None, evidence=ev)
            image_confidence(confidence_features(res.features, r.confidence))
            t2, c2 = time.perf_counter(), time.process_time()
            out["evidence"].append(t1 - t)
            out["refine"].append(t2 - t1)
            out["evidence_cpu"].append(c1 - c)
            out["refine_cpu"].append(c2 - c1)
            out["default"].append(default.calibrate_keypoints(img, r.keypoints).timings["refine_image"])
        return {k: 1e3 * np.array(v) for k, v in out.items()}

    lines = [f"weights: {cal.weights_keypoints}", ""]
    if (args.data / args.split / "labels.jsonl").is_file():
        labels = read_labels(args.data / args.split / "labels.jsonl")
        rows0, rows1, rows2 = [], [], []

        def row(camera):  # type: ignore[no-untyped-def]
            if camera is None:
                return {"predicted": False, "distances": []}
            return {"predicted": True, "distances": frame_distances(camera, rec)}

        for rec in labels:
            img = read_image(str(args.data / args.split / f"{rec['id']}.jpg"))
            r = cal.calibrate(img)
            rows0.append(row(r.camera))
            rows1.append(row(refined(r, img) if r.camera is not None else None))
            rows2.append(row(judged(r, img)))
        keys = ("completeness", "pck@5", "pck@10", "all@10", "median_px")
        lines += [f"real frames ({args.split}, {len(labels)}): | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
        for name, rows in (("keypoint camera", rows0), ("+ image refinement", rows1), ("+ image judge (default)", rows2)):
            s = summarise(rows, (5, 10))
            lines.append(f"| {name} | " + " | ".join(f"{s[k]:.3f}" for k in keys) + " |")
        lines.append("")
    if args.synthetic:
        acc: dict[str, list[float]] = {"keypoint camera": [], "+ image refinement": [], "+ image judge (default)": []}

        def acc5(camera, f):  # type: ignore[no-untyped-def]
            if camera is None:  # a missed frame counts against completeness, not accuracy
                return None
            return float(evaluate_camera(camera, f.annotation, (960, 540), (5.0,)).accuracy[0])

        for i in range(args.synthetic):
            f = render_frame(args.seed, i)
            r = cal.calibrate(f.image)
            cams = (r.camera, refined(r, f.image) if r.camera is not None else None, judged(r, f.image))
            for name, cam in zip(acc, cams, strict=True):
                a = acc5(cam, f)
                if a is not None:
                    acc[name].append(a)
        lines += [f"synthetic frames (seed {args.seed}, {args.synthetic}): | Score | Acc@5 | completeness |", "|---|---|---|---|"]
        for name, a in acc.items():
            comp = len(a) / args.synthetic
            lines.append(f"| {name} | {comp * np.mean(a):.4f} | {np.mean(a):.4f} | {comp:.3f} |")
        lines.append("")
    ms = cost_pass()

    def fig(key: str) -> str:
        return f"{np.median(ms[key]):.1f} / {np.percentile(ms[key], 90):.1f}"

    lines += [
        f"cost per frame, ms median / p90 ({len(ms['refine'])} frames, timed after the model passes; wall, and this "
        "process's CPU time):",
        "",
        "| step | wall | CPU |",
        "|---|---|---|",
        f"| marking evidence | {fig('evidence')} | {fig('evidence_cpu')} |",
        f"| refinement + confidence (from the evidence) | {fig('refine')} | {fig('refine_cpu')} |",
        f"| both | {np.median(ms['evidence'] + ms['refine']):.1f} / {np.percentile(ms['evidence'] + ms['refine'], 90):.1f}"
        f" | {np.median(ms['evidence_cpu'] + ms['refine_cpu']):.1f} / "
        f"{np.percentile(ms['evidence_cpu'] + ms['refine_cpu'], 90):.1f} |",
        f"| default path (evidence, judged candidates, refinement) | {fig('default')} | |",
    ]
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
