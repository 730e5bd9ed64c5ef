"""Validation of a training run: detection metrics in source pixels, the camera Score, checkpoint selection.

Every epoch the loop validates on held-out frames (:func:`validate`): heatmap loss and MSE, keypoint/endpoint
L2 and precision/recall of the decoded detections (:func:`match_metrics`) and, for keypoints, the SoccerNet
camera Score of calibrating each frame (:func:`camera_score`). The metrics are also used by tools that score
checkpoints outside a run, hence a module of their own.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from pitchcal.models.heatmaps import KeypointCodec, resize_points
from pitchcal.train.data import DataConfig, FrameDataset, make_source
from pitchcal.train.runner import Runner, collate

logger = logging.getLogger(__name__)

__all__ = ["camera_score", "match_metrics", "selection_value", "validate", "validation_data"]


def match_metrics(pred: np.ndarray, conf: np.ndarray, truth: np.ndarray, thr: float) -> dict[str, float]:
    """Detections vs truth. ``pred``/``truth`` (M, P, 2) px (NaN truth = absent), ``conf`` (M, P).

    Returns mean/median L2 of matched points, precision, recall and the counts of misses and false points.
    """
    present = np.isfinite(truth).all(axis=-1)
    detected = conf > thr
    tp = present & detected
    d = np.linalg.norm(pred - truth, axis=-1)[tp]
    n_det, n_true, n_tp = int(detected.sum()), int(present.sum()), int(tp.sum())
    return {
        "l2_mean": float(d.mean()) if d.size else math.nan,
        "l2_median": float(np.median(d)) if d.size else math.nan,
        "precision": n_tp / n_det if n_det else math.nan,
        "recall": n_tp / n_true if n_true else math.nan,
        "misses": float(n_true - n_tp),
        "false_points": float(n_det - n_tp),
    }


@torch.no_grad()
def validate(
    model: torch.nn.Module,
    runner: Runner,
    loader: Any,
    loss_name: str,
    annotations: list[Mapping[str, Any] | None] | None = None,
    target: str = "",
) -> dict[str, float]:
    """Validation loss, heatmap MSE and detection metrics in source-frame pixels.

    The loss is computed against the stage's ``target``; the MSE against the run's codec target (so it stays
    comparable across stages). With ``annotations`` (one per validation frame, in loader order; keypoint task) the decoded keypoints are
    also calibrated and the cameras scored (:func:`camera_score`).
    """
    model.eval()
    losses, mses = [], []
    preds, confs, truths = [], [], []
    whs: list[tuple[int, int]] = []
    for batch in loader:
        out = runner.forward(model, batch)
        t = runner.targets(batch)
        ts = runner.targets(batch, target) if target else t
        losses.append(float(runner.loss(out, ts, loss_name)))
        mses.append(float(runner.heat_mse(out, t)))
        wh = batch["image_wh"].numpy()
        if isinstance(runner.codec, KeypointCodec):
            p, c = runner.codec.decode(out)
            truth = batch["keypoints"].numpy().copy()
            truth[~t["visible"].cpu().numpy()] = np.nan
        else:
            dec = runner.codec.decode(out[0], out[1])
            p, c = dec["endpoints"], dec["confidence"]
            truth = batch["lines"].numpy().copy()
            truth[t["presence"].cpu().numpy() < 0.5] = np.nan
        p_np, c_np = np.asarray(p, dtype=np.float32), np.asarray(c, dtype=np.float32)
        for i in range(len(wh)):
            src = (int(wh[i][0]), int(wh[i][1]))
            whs.append(src)
            pi = resize_points(p_np[i], runner.input_wh, src)
            ti = resize_points(truth[i], runner.input_wh, src)
            if pi.ndim == 3:  # lines: endpoints in either order
                flipped = pi[:, ::-1]
                swap = np.nansum(np.linalg.norm(flipped - ti, axis=-1), -1) < np.nansum(
                    np.linalg.norm(pi - ti, axis=-1), -1
                )
                pi = np.where(swap[:, None, None], flipped, pi)
                ci = np.repeat(c_np[i][:, None], 2, axis=1)
                pi, ti = pi.reshape(-1, 2), ti.reshape(-1, 2)
                preds.append(pi), truths.append(ti), confs.append(ci.reshape(-1))
            else:
                preds.append(pi), truths.append(ti), confs.append(c_np[i])
    metrics = match_metrics(
        np.stack(preds), np.stack(confs), np.stack(truths), runner.config.val_conf_threshold
    )
    metrics["loss"] = float(np.mean(losses))
    metrics["mse"] = float(np.mean(mses))
    p_, r_ = metrics["precision"], metrics["recall"]
    metrics["f1"] = 2 * p_ * r_ / (p_ + r_) if p_ + r_ > 0 else 0.0
    if annotations is not None and isinstance(runner.codec, KeypointCodec):
        kp = np.concatenate([np.stack(preds), np.stack(confs)[..., None]], axis=-1)
        metrics.update(camera_score(kp, annotations, whs))
    model.train()
    return metrics


def camera_score(
    keypoints: np.ndarray,
    annotations: list[Mapping[str, Any] | None],
    image_wh: list[tuple[int, int]] | None = None,
) -> dict[str, float]:
    """Calibrate each frame from its keypoints and score the cameras with the SoccerNet metric.

    Args:
        keypoints: (M, 57, 3) x, y px (960x540 frames unless ``image_wh``) and confidence.
        annotations: M SoccerNet-normalised annotations (None = frame skipped).

    Returns:
        ``completeness`` (cameras found / frames), ``acc5`` (mean Acc@5 of the found cameras) and ``score`` =
        completeness x acc5; ``{}`` when the calibration engine or the evaluator is not installed.
    """
    try:
        from pitchcal.calibrate import calibrate
        from pitchcal.evaluate import SCORE_THRESHOLD, evaluate_camera
    except ImportError as exc:
        logger.warning("no camera Score in validation: %s", exc)
        return {}
    found, accs, frames = 0, [], 0
    for i, ann in enumerate(annotations):
        if ann is None:
            continue
        frames += 1
        wh = image_wh[i] if image_wh is not None else (960, 540)
        result = calibrate(keypoints[i], image_size=wh)
        if result.camera is None:
            continue
        found += 1
        res = evaluate_camera(result.camera, ann, wh, thresholds=(SCORE_THRESHOLD,))
        accs.append(float(res.accuracy[0]))
    completeness = found / frames if frames else 0.0
    acc5 = float(np.mean(accs)) if accs else 0.0
    return {"completeness": completeness, "acc5": acc5, "score": completeness * acc5}


def selection_value(metrics: Mapping[str, float], select: str) -> float:
    """Lower is better."""
    if select == "f1":
        return -metrics["f1"] if math.isfinite(metrics["f1"]) else math.inf
    if select == "score":
        return -metrics["score"] if "score" in metrics else math.inf
    v = metrics["l2_mean" if select == "l2" else "mse"]
    return v if math.isfinite(v) else math.inf


def validation_data(val_spec: str | None, d: DataConfig) -> tuple[Any, list[Mapping[str, Any] | None]]:
    """(the validation loader or None, the annotation of each validation frame for the camera Score)."""
    if val_spec is None:
        return None, []
    val_source = make_source(val_spec, d, d.val_seed, cache=True)
    n_val = d.val_frames if val_spec == "synthetic" else 0
    val_ds = FrameDataset(val_source, n_val)
    loader = torch.utils.data.DataLoader(val_ds, batch_size=d.batch_size, collate_fn=collate)
    return loader, [_annotation(val_source, i) for i in range(len(val_ds))]


def _annotation(source: Any, index: int) -> Mapping[str, Any] | None:
    """The SoccerNet annotation of a validation frame (synthetic frames carry one; folders: the json)."""
    from pitchcal.train.data import FolderSource

    if isinstance(source, FolderSource):
        try:
            from pitchcal.annotations import AnnotationError, load_annotation

            return load_annotation(source.pairs[index][1])
        except (ImportError, AnnotationError):
            return None
    rec = source.record(index)
    return rec.annotation
