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
from _variants import real_frames_table, synthetic_table  # noqa: E402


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

    from pitchcal.evidence import (
        confidence_features,
        image_confidence,
        marking_evidence,
        refine_with_image,
    )
    from pitchcal.pipeline import Calibrator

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
    names = ("keypoint camera", "+ image refinement", "+ image judge (default)")

    def three(img: np.ndarray) -> tuple[object, object, object]:
        """The keypoint camera, it refined against the image, and the default path's, from one model pass."""
        r = cal.calibrate(img)
        return r.camera, refined(r, img) if r.camera is not None else None, judged(r, img)

    split = args.data / args.split
    if (split / "labels.jsonl").is_file():
        lines += real_frames_table(split, names, three, lambda n: f"{args.split}, {n}")
    if args.synthetic:
        lines += synthetic_table(args.seed, args.synthetic, names, three)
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
