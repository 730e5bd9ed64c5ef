"""Synthetic-frame benchmark: frames/s per core and the issue's quality checks.

Speed: ``render_frame`` (camera sampling, rendering, annotation simulation, exact truth) on one thread at
960x540, 480x270 and 320x180, as wall-clock and CPU-time rates (the CPU rate is what one core gives when the
machine is shared). Quality on ``--frames`` frames at 960x540: the ground-truth camera scored by
:func:`pitchcal.evaluate.evaluate_camera` against the generated annotation (Acc@5 must be 1.0), and the
annotation pipeline (:func:`pitchcal.annotations.derive`, without the left/right remap so labels stay those of the
truth) recovering the exact keypoints (median error must be < 1 px).

    .venv/bin/python bench/synth_speed.py [--frames 500] [--speed-frames 30] [--out bench/results/synth.md]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from pitchcal.annotations import derive
from pitchcal.evaluate import evaluate_camera
from pitchcal.pitch import Keypoint
from pitchcal.synth import SynthConfig, render_frame

ROOT = Path(__file__).resolve().parents[1]


def speed(wh: tuple[int, int], n: int, seed: int = 100) -> tuple[float, float]:
    """(wall frames/s, CPU frames/s) of render_frame at ``wh`` on one thread."""
    cfg = SynthConfig(image_wh=wh)
    render_frame(seed, 10_000, cfg)  # warm caches (textures, pose table)
    w0, c0 = time.perf_counter(), time.process_time()
    for i in range(n):
        render_frame(seed, i, cfg)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return n / wall, n / cpu


def quality(n: int, seed: int = 0) -> dict[str, float]:
    cfg = SynthConfig()
    acc, errors, views, n_kp, n_true = [], [], {}, 0, 0
    err_dist: list[float] = []
    worst: list[tuple[float, int, str, bool]] = []
    for i in range(n):
        f = render_frame(seed, i, cfg)
        views[f.view] = views.get(f.view, 0) + 1
        res = evaluate_camera(f.camera, f.annotation, cfg.image_wh, thresholds=(5.0,))
        acc.append(float(res.accuracy[0]))
        d = derive(f.annotation, *cfg.image_wh, remap=False)
        both = np.isfinite(d.keypoints[:, 0]) & np.isfinite(f.keypoints[:, 0])
        n_kp += int(both.sum())
        n_true += int(np.isfinite(f.keypoints[:, 0]).sum())
        err = np.linalg.norm(d.keypoints[both] - f.keypoints[both], axis=1).tolist()
        for k, ek in zip(np.flatnonzero(both), err, strict=True):
            if ek > 5.0:
                worst.append((ek, i, Keypoint(int(k)).name, f.camera.has_distortion))
        (err_dist if f.camera.has_distortion else errors).extend(err)
    e_d = np.asarray(err_dist) if err_dist else np.array([np.nan])
    e = np.asarray(errors)
    return {
        "frames": n,
        "acc5_mean": float(np.mean(acc)),
        "acc5_min": float(np.min(acc)),
        "acc5_ones": float(np.mean(np.asarray(acc) == 1.0)),
        "kp_matched": n_kp,
        "kp_true": n_true,
        "kp_median_px": float(np.median(e)),
        "kp_p90_px": float(np.percentile(e, 90)),
        "kp_p99_px": float(np.percentile(e, 99)),
        "kp_max_px": float(np.max(e)),
        "kp_dist_n": len(err_dist),
        "kp_dist_median_px": float(np.median(e_d)),
        "kp_dist_p90_px": float(np.percentile(e_d, 90)),
        **{f"view_{k}": v for k, v in sorted(views.items())},
        "over_5px": len(worst),
        "worst": sorted(worst, reverse=True)[:5],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--speed-frames", type=int, default=30)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "synth.md")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rows = []
    for wh in ((960, 540), (480, 270), (320, 180)):
        wall, cpu = speed(wh, args.speed_frames)
        rows.append((wh, wall, cpu))
        print(
            f"{wh[0]}x{wh[1]}: {wall:.1f} frames/s wall, {cpu:.1f} frames/s per CPU-second ({1000 / cpu:.0f} ms)"
        )
    t0 = time.perf_counter()
    q = quality(args.frames)
    print(f"quality on {args.frames} frames ({time.perf_counter() - t0:.0f} s): {q}")
    lines = [
        "# Synthetic frames: speed and quality",
        "",
        "Produced by `.venv/bin/python bench/synth_speed.py"
        + (f" --frames {args.frames}" if args.frames != 500 else "")
        + "` (one OpenCV thread; the 2-core machine is shared, so the CPU-time rate is the per-core figure).",
        "",
        "## Speed (`render_frame`: camera sampling, rendering, annotation, exact truth)",
        "",
        "| size | frames/s (wall) | frames/s per core (CPU time) | ms/frame (CPU) |",
        "|---|---|---|---|",
        *[f"| {w}x{h} | {wall:.1f} | {cpu:.1f} | {1000 / cpu:.0f} |" for (w, h), wall, cpu in rows],
        "",
        f"## Quality on {q['frames']} frames at 960x540 (seed 0, default config)",
        "",
        f"- Ground-truth camera vs generated annotation, SoccerNet Acc@5: mean {q['acc5_mean']:.4f}, "
        f"min {q['acc5_min']:.4f}, frames at 1.0: {100 * q['acc5_ones']:.1f}%",
        f"- Annotation pipeline (`derive`, remap off) vs exact keypoints: {q['kp_matched']} keypoints matched "
        f"(of {q['kp_true']} true in-image); undistorted frames: error median {q['kp_median_px']:.4f} px, "
        f"p90 {q['kp_p90_px']:.3f}, p99 {q['kp_p99_px']:.3f}, max {q['kp_max_px']:.2f} px; frames with radial "
        f"distortion ({q['kp_dist_n']} keypoints; `derive` fits straight lines): median "
        f"{q['kp_dist_median_px']:.3f} px, p90 {q['kp_dist_p90_px']:.3f} px",
        f"- Keypoints off by more than 5 px: {q['over_5px']}; worst (error px, frame, keypoint, distorted): "
        + "; ".join(f"{e:.1f} {i:05d} {n} {d}" for e, i, n, d in q["worst"]),
        "- Views: " + ", ".join(f"{k[5:]} {v}" for k, v in q.items() if k.startswith("view_")),
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()
