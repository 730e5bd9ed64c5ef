"""How the adaptive flip test's threshold (``Calibrator(flip_below=T)``) trades model passes for accuracy.

    .venv/bin/python bench/flip_below.py [--seed 424242] [--frames 200] [--data runs/data/real-kp32]
        [--thresholds 0.5 0.8 0.9 0.95 0.97 1] [--markdown F]

Each frame is calibrated twice, as ``pitchcal calibrate`` does it: from the image alone (``--no-flip-test``) and
with the flip test (``--flip-below 1``). The adaptive flip test with threshold T keeps the first camera where its
image confidence is at least T and takes the second elsewhere (what ``flip_below=T`` computes, up to ONNX
Runtime's rounding between batch sizes: ``tests/test_adaptive_flip.py``), so one pair of runs gives every
threshold. The sets: synthetic 960x540 frames of ``--seed`` (exact ground truth: completeness x Acc@5, the
Score of ``bench/cpu_speed.py``), and the real-kp32 frames of the training clips (``train``) and of the held-out
clips (``valid``, ``bench/real_frames.py``'s), with ``bench/real_frames.py``'s metric. Choose T on the synthetic
seed and ``train``, and read ``valid`` as the check.

Data: ``real-kp32``, "soccer-field-localization" v9 by adzuki on Roboflow Universe, CC BY 4.0.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402

POINT_METRICS = ("completeness", "pck@5", "pck@10", "all@5", "all@10", "all@20", "median_px")


def _pairs(cals: tuple, images: list) -> list[tuple]:  # type: ignore[type-arg]
    """(result from the image alone, result with the flip test) per image, four images per model batch."""
    out = []
    for k in range(0, len(images), 4):
        chunk = images[k : k + 4]
        out += list(zip(*(c.calibrate_batch(chunk) for c in cals), strict=True))
    return out


def _synthetic(cals: tuple, seed: int, n: int) -> list[tuple[float, float, float]]:
    """(confidence alone, Acc@5 alone, Acc@5 with the flip test) per synthetic frame (0 without a camera)."""
    from pitchcal.evaluate import evaluate_camera
    from pitchcal.synth import render_frame

    frames = [render_frame(seed, i) for i in range(n)]
    rows = []
    for f, pair in zip(frames, _pairs(cals, [f.image for f in frames]), strict=True):
        acc = [float(evaluate_camera(r.camera, f.annotation, (960, 540), (5.0,)).accuracy[0]) if r.camera else 0.0
               for r in pair]  # fmt: skip
        rows.append((pair[0].confidence, acc[0], acc[1]))
    return rows


def _real(cals: tuple, split: Path) -> tuple[list, list]:  # type: ignore[type-arg]
    """The labels of a real-kp32 split and, per frame, (confidence alone, camera alone, camera with the flip test)."""
    from pitchcal.datasets.kp32 import read_labels

    labels = read_labels(split / "labels.jsonl")
    pairs = _pairs(cals, [split / f"{rec['id']}.jpg" for rec in labels])
    return labels, [(a.confidence, a.camera, f.camera) for a, f in pairs]


def _point_summary(labels: list, cams: list) -> dict:  # type: ignore[type-arg]
    """``bench/real_frames.py``'s metric of one camera (or None) per labelled frame."""
    from pitchcal.evaluate.point_metric import frame_distances, summarise

    rows = [{"predicted": cam is not None, "distances": frame_distances(cam, rec) if cam is not None else []}
            for rec, cam in zip(labels, cams, strict=True)]  # fmt: skip
    return summarise(rows, (5, 10, 20))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=424242, help="synthetic frames' seed (not cpu_speed's 990001)")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--data", type=Path, default=REPO / "runs" / "data" / "real-kp32")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.5, 0.8, 0.9, 0.95, 0.97, 1.0])
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import numpy as np

    from pitchcal.pipeline import Calibrator

    cals = (Calibrator(flip_test=False), Calibrator(flip_below=1.0))
    thresholds = [0.0, *args.thresholds]
    lines = [
        "# The adaptive flip test's threshold (`bench/flip_below.py`)",
        "",
        f"    .venv/bin/python bench/flip_below.py --seed {args.seed} --frames {args.frames} --thresholds "
        + " ".join(f"{t:g}" for t in args.thresholds),
        "",
        "T = 0: the flip test only where the image alone gives no camera; T = 1: on every image (two model "
        "passes). \"mirrored\": the share of frames whose direct camera's image confidence is below T (their "
        "mirrored pass runs).",
        "",
        f"## Synthetic frames (seed {args.seed}, {args.frames} frames, 960x540): Score = completeness x Acc@5",
        "",
        "| T | mirrored | Score |",
        "|---|---|---|",
    ]
    syn = np.array(_synthetic(cals, args.seed, args.frames))
    for t in thresholds:
        pick = syn[:, 0] < t
        lines.append(f"| {t:g} | {pick.mean():.2f} | {np.where(pick, syn[:, 2], syn[:, 1]).mean():.4f} |")
    for split in ("train", "valid"):
        folder = args.data / split
        if not (folder / "labels.jsonl").is_file():
            lines += ["", f"## real-kp32 {split}: no labels at {folder} (run bench/real_frames.py once to make them)"]
            continue
        labels, per = _real(cals, folder)
        lines += ["", f"## real-kp32 `{split}` ({len(labels)} frames)", "",
                  "| T | mirrored | " + " | ".join(POINT_METRICS) + " |", "|---|---|" + "---|" * len(POINT_METRICS)]
        for t in thresholds:
            pick = [c < t for c, _, _ in per]
            s = _point_summary(labels, [f if p else a for p, (_, a, f) in zip(pick, per, strict=True)])
            cells = " | ".join(f"{s[m]:.3f}" for m in POINT_METRICS)
            lines.append(f"| {t:g} | {np.mean(pick):.2f} | {cells} |")
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
