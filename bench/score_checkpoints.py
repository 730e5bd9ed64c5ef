"""Score keypoint checkpoints on synthetic frames: keypoint L2 / precision / recall and the camera Score.

    .venv/bin/python bench/score_checkpoints.py --frames 48 --seed 2000003 runs/RUN/best.safetensors ...

(How the embedded default model's epoch was picked: the validation seed 1000003 and the unseen seed 2000003.)
Keypoints are compared in 960x540 pixels at confidence 0.5; the Score is completeness x Acc@5 of
``pitchcal.calibrate`` cameras against each frame's annotation.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from pitchcal.models.checkpoint import load_model
from pitchcal.models.heatmaps import KeypointCodec, resize_points
from pitchcal.train.data import SyntheticSource, to_sample
from pitchcal.train.loop import camera_score, collate, match_metrics


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("weights", nargs="+", help="safetensors weights files")
    ap.add_argument("--frames", type=int, default=48, help="synthetic frames")
    ap.add_argument("--seed", type=int, default=2000003, help="synthetic seed (not a training seed)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    recs = None
    for path in args.weights:
        model, cc, meta = load_model(path)
        codec, wh = KeypointCodec(cc), tuple(meta["input_wh"])
        if recs is None:
            src = SyntheticSource(args.seed, wh, {"supersample": 2})
            recs = [src.record(i) for i in range(args.frames)]
        preds, confs = [], []
        t0 = time.perf_counter()
        for i in range(0, len(recs), 8):
            b = collate([to_sample(r) for r in recs[i : i + 8]])
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
                p, c = codec.decode(model(b["image"]))
            preds.append(resize_points(p, wh, (960, 540)))
            confs.append(c)
        t_model = time.perf_counter() - t0
        p, c = np.concatenate(preds), np.concatenate(confs)
        t = np.stack([resize_points(r.keypoints, wh, (960, 540)) for r in recs])
        x, y = t[..., 0], t[..., 1]
        t[~(np.isfinite(t).all(-1) & (x >= -0.5) & (x <= 959.5) & (y >= -0.5) & (y <= 539.5))] = np.nan
        m = match_metrics(p, c, t, 0.5)
        sc = camera_score(np.concatenate([p, c[..., None]], -1), [r.annotation for r in recs])
        print(
            f"{path} (epoch {meta.get('epoch')}): L2 mean {m['l2_mean']:.2f} median {m['l2_median']:.2f} px, "
            f"precision {m['precision']:.3f} recall {m['recall']:.3f} | completeness {sc.get('completeness', 0):.3f} "
            f"acc@5 {sc.get('acc5', 0):.3f} score {sc.get('score', 0):.3f} | model {1000 * t_model / len(recs):.0f} ms/frame",
            flush=True,
        )


if __name__ == "__main__":
    main()
