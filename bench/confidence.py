"""The image confidence: fit its logistic map on real frames of one split, check its reliability on another.

    .venv/bin/python bench/confidence.py [--data runs/data/real-kp32] [--fit-split train --fit-weights REV]
        [--eval-split valid --eval-weights FILE_OR_REV] [--markdown F]

A camera is *right* when every labelled point of its frame is within 10 px. Each frame is calibrated as
``pitchcal calibrate`` does (the engine with the image judging its candidate cameras, then the marking-pixel
refinement); the features of the returned
camera (:attr:`pitchcal.evidence.ImageRefineOutcome.features` and the engine's confidence) are mapped to a
probability by a logistic regression fitted on ``--fit-split`` with the ``--fit-weights`` model (default: the
synthetic-only model of an earlier commit, which never saw those frames, so its mistakes are real ones). The
reliability table (predicted vs observed, 10 bins) and the share of right cameras among those with p >= 0.9 are
then measured on ``--eval-split`` (the clips held out from training) with ``--eval-weights``. Model outputs are
cached under ``runs/cache/`` per weights file and split.

Data: ``real-kp32``, "soccer-field-localization" v9 by adzuki on Roboflow Universe, CC BY 4.0.
"""

from __future__ import annotations

import argparse
import hashlib
import pickle
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402
from real_frames import weights_from_spec  # noqa: E402

SYNTHETIC_ONLY_REV = "a7dd28b"
"""A commit whose embedded default model is the synthetic-only one (trained before any real frame was used)."""


def _detections(weights: Path | None, frames: Path, labels: list) -> dict:
    """id -> (camera before image refinement, keypoints (57, 3)) of the Calibrator, cached."""
    from pitchcal.pipeline import Calibrator, default_weights

    w = weights if weights is not None else default_weights("keypoints")
    assert w is not None
    key = hashlib.sha256(Path(w).read_bytes()).hexdigest()[:12]
    cache = REPO / "runs" / "cache" / f"detections_{key}_{frames.name}.pkl"
    if cache.is_file():
        return pickle.loads(cache.read_bytes())
    cal = Calibrator(w, refine_image=False)
    out = {}
    for rec in labels:
        r = cal.calibrate(str(frames / f"{rec['id']}.jpg"))
        out[rec["id"]] = (r.camera, r.keypoints, r.confidence)
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(pickle.dumps(out))
    return out


def _rows(det: dict, frames: Path, labels: list) -> tuple[np.ndarray, np.ndarray]:
    """(N, F) confidence features of the returned cameras and (N,) whether each is right (all points <= 10 px).

    From the cached keypoints, each frame is calibrated as the Calibrator does by default: the engine with the
    image judging its candidates, then the marking-pixel refinement of the camera it returns."""

    from pitchcal.calibrate import calibrate
    from pitchcal.evaluate.point_metric import frame_distances
    from pitchcal.evidence import ImageJudge, confidence_features
    from pitchcal.pipeline import DETECTOR_SOLVER
    from pitchcal.pipeline.images import read_image

    feats, right = [], []
    for rec in labels:
        _, kp, _ = det[rec["id"]]
        img = read_image(str(frames / f"{rec['id']}.jpg"))
        judge = ImageJudge(kp, img)
        res = calibrate(kp, None, None, (img.shape[1], img.shape[0]), DETECTOR_SOLVER, judge)
        if res.camera is None:
            continue
        out = judge.refine(res.camera)
        feats.append(confidence_features(out.features, res.confidence))
        right.append(bool(np.all(frame_distances(out.camera, rec) <= 10.0)))
    return np.array(feats), np.array(right)


def _fit(x: np.ndarray, y: np.ndarray, l2: float = 1.0) -> np.ndarray:
    """Logistic regression (intercept first, L2 on the slopes) by Newton's method."""
    xb = np.column_stack([np.ones(len(x)), x])
    w = np.zeros(xb.shape[1])
    reg = np.full(xb.shape[1], l2)
    reg[0] = 0.0
    for _ in range(50):
        p = 1 / (1 + np.exp(-xb @ w))
        g = xb.T @ (p - y) + reg * w
        h = (xb * (p * (1 - p))[:, None]).T @ xb + np.diag(reg)
        step = np.linalg.solve(h, g)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return w


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=REPO / "runs" / "data" / "real-kp32")
    ap.add_argument("--fit-split", default="train")
    ap.add_argument("--fit-weights", default=SYNTHETIC_ONLY_REV)
    ap.add_argument("--eval-split", default="valid")
    ap.add_argument("--eval-weights", default=None, help="default: the embedded model")
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import tempfile

    import torch

    from pitchcal.datasets.kp32 import read_labels
    from pitchcal.evidence import CONFIDENCE_FEATURES, image_confidence

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        fit_frames = args.data / args.fit_split
        fit_labels = read_labels(fit_frames / "labels.jsonl")
        fw = weights_from_spec(args.fit_weights, tmp)
        x, y = _rows(_detections(fw, fit_frames, fit_labels), fit_frames, fit_labels)
        w = _fit(x, y)
        print(f"fitted on {len(y)} cameras of {args.fit_split} ({y.mean():.3f} right) with {args.fit_weights}:")
        slopes = "; ".join(f"{n} {c:+.4f}" for n, c in zip(CONFIDENCE_FEATURES, w[1:], strict=True))
        print(f"  intercept {w[0]:+.4f}; {slopes}")
        ev_frames = args.data / args.eval_split
        ev_labels = read_labels(ev_frames / "labels.jsonl")
        ew = None if args.eval_weights is None else weights_from_spec(args.eval_weights, tmp)
        xe, ye = _rows(_detections(ew, ev_frames, ev_labels), ev_frames, ev_labels)
    lines = [f"Fitted coefficients (intercept, {', '.join(CONFIDENCE_FEATURES)}): {np.round(w, 4).tolist()}", ""]
    for name, coef in (("shipped", None), ("refitted", w)):
        p = np.array([image_confidence(f, coef) for f in xe])
        hi = p >= 0.9
        keep = hi.sum() / max(ye.sum(), 1)
        prec = ye[hi].mean() if hi.any() else float("nan")
        lines.append(
            f"**{name} map** on {args.eval_split} ({len(ye)} cameras, {ye.mean():.3f} right): p >= 0.9 on "
            f"{hi.sum()} cameras, {prec:.3f} of them right; they are {keep:.3f} of the right cameras"
        )
        lines += ["", "| predicted p | cameras | mean p | observed right |", "|---|---|---|---|"]
        for b in range(10):
            m = (p >= b / 10) & ((p < (b + 1) / 10) | (b == 9))
            if m.any():
                lines.append(f"| {b / 10:.1f}-{(b + 1) / 10:.1f} | {m.sum()} | {p[m].mean():.3f} | {ye[m].mean():.3f} |")
        lines.append("")
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
