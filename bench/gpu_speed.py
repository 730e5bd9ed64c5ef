"""Keypoint model on a GPU: images/s at batch 1 and 128, model only and end to end (fp16 autocast).

    .venv/bin/python bench/gpu_speed.py [--batches 1 128] [--frames 256] [--workers N] [--no-flip-test]
        [--weights-keypoints F] [--video CLIP ...] [--video-frames N] [--markdown F]

Needs CUDA; on a machine without it this prints that no GPU is present and exits 0 (no figure is made up).

- model only: ``Calibrator.detector._forward`` (the keypoint model, with the flip test unless
  ``--no-flip-test``) on a resident random (B, 3, H, W) batch at the model's input size, fp16 autocast, CUDA
  synchronised; 3 warm-up passes, then the median of 10 timed passes.
- end to end: ``--frames`` synthetic 960x540 frames (seed 990001, rendered before timing, held in memory) through
  ``Calibrator(device="cuda", batch_size=B)`` and the pipelined run of ``pitchcal calibrate --workers N``
  (decoding ahead, the GPU model, the per-image calibration in N CPU processes; default: all cores but one),
  timed after a warm-up batch (cuDNN autotuning, the workers' start).
- video (``--video CLIP ...``): ``pitchcal video CLIP --device cuda --batch B`` as a user runs it (a whole
  process: decoding once with PyAV, the model in fp16 on batches of B frames, following between keyframes, the
  stabiliser and the image check), for each batch size and with ``--keyframes 1`` (the model on every frame) and
  the default keyframes, and the same command on the CPU for the ratio; frames/s from its ``summary.json``.
  Real clips: ``../shared/data/real-clips/*.mp4`` (measured there, never copied).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 128])
    ap.add_argument("--frames", type=int, default=256)
    ap.add_argument("--workers", type=int, default=max(1, (os.cpu_count() or 2) - 1))
    ap.add_argument("--no-flip-test", action="store_true")
    ap.add_argument("--weights-keypoints", default=None)
    ap.add_argument("--video", type=Path, nargs="*", default=[], help="clips for `pitchcal video` on the GPU")
    ap.add_argument("--video-frames", type=int, default=300, help="first N frames of each clip (0: all)")
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    import torch

    if not torch.cuda.is_available():
        print("no GPU present (torch.cuda.is_available() is False): nothing measured")
        return 0
    import numpy as np

    from pitchcal.pipeline import Calibrator
    from pitchcal.run import SolvePool, ordered_map, pipeline_threads
    from pitchcal.synth import render_frame

    name = torch.cuda.get_device_name(0)
    lines = [
        f"# Keypoint model on {name} (`bench/gpu_speed.py`)",
        "",
        f"torch {torch.__version__}, fp16 autocast, flip test {not args.no_flip_test}; end to end: {args.frames} "
        f"frames 960x540 in memory, per-image calibration in {args.workers} CPU processes "
        f"({os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}).",
        "",
        "| batch | model only images/s | model ms/batch | end to end images/s |",
        "|---|---|---|---|",
    ]
    frames = [render_frame(990001, i % 64).image for i in range(args.frames)]
    for b in args.batches:
        cal = Calibrator(args.weights_keypoints, device="cuda", batch_size=b, flip_test=not args.no_flip_test)
        w, h = cal.input_wh
        x = np.random.default_rng(0).random((b, 3, h, w), dtype=np.float32)
        for _ in range(3):
            cal.detector._forward(x, None)  # the networks and the flip merge, as calibrate runs them
        torch.cuda.synchronize()
        times = []
        for _ in range(10):
            t0 = time.perf_counter()
            cal.detector._forward(x, None)
            torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
        model_s = float(np.median(times))
        chunks = [frames[k : k + b] for k in range(0, len(frames), b)]
        with SolvePool(cal, args.workers) as pool:
            cal.calibrate_batch(frames[:b], solve_pool=pool)  # warm-up: cuDNN autotuning, the workers' start
            threads = pipeline_threads(args.workers, b)
            t0 = time.perf_counter()
            n = 0
            for res in ordered_map(functools.partial(cal.calibrate_batch, solve_pool=pool), chunks, threads):
                n += len(res)
        e2e = n / (time.perf_counter() - t0)
        lines.append(f"| {b} | {b / model_s:.1f} | {1000 * model_s:.2f} | {e2e:.1f} |")
        del cal
        torch.cuda.empty_cache()
    if args.video:
        lines += ["", *video_rows(args.video, args.batches, args.video_frames)]
    emit(lines, args.markdown)
    return 0


def _video_fps(clip: Path, out: Path, options: list[str]) -> tuple[float, int]:
    """``pitchcal video`` on ``clip`` (a whole process, a fresh output folder) -> (frames/s, cameras written)."""
    script = Path(sys.executable).with_name("pitchcal")
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    res = subprocess.run([str(script), "video", str(clip), "--out", str(out), *options], env=env,
                         capture_output=True, text=True, check=False)  # fmt: skip
    if res.returncode not in (0, 3):
        raise RuntimeError(f"pitchcal video {clip.name} {' '.join(options)} failed:\n{res.stderr[-3000:]}")
    summary = json.loads((out / "summary.json").read_text())
    return float(summary["frames_per_second"]), int(summary["with_camera"])


def video_rows(clips: list[Path], batches: list[int], max_frames: int) -> list[str]:
    """The video table: frames/s of ``pitchcal video`` on the GPU per batch size, keyframes 1 and the default,
    against the CPU's default run of the same frames."""
    rows = [
        f"`pitchcal video` (whole processes; first {max_frames or 'all'} frames of each clip):",
        "",
        "| clip | run | frames/s | vs CPU default | cameras |",
        "|---|---|---|---|---|",
    ]
    from real_video import first_frames  # the same lossless first-N-frames copy as the CPU video bench

    with tempfile.TemporaryDirectory(prefix="pitchcal-gpu-video-") as tmp:
        for clip in clips:
            src = first_frames(clip, max_frames, Path(tmp)) if max_frames > 0 else clip
            cpu_fps, cpu_cams = _video_fps(src, Path(tmp) / f"{clip.stem}-cpu", [])
            rows.append(f"| {clip.stem} | CPU, default | {cpu_fps:.2f} | 1.00x | {cpu_cams} |")
            for b in batches:
                for keyframes in ("1", None):
                    opts = ["--device", "cuda", "--batch", str(b)] + (["--keyframes", keyframes] if keyframes else [])
                    fps, cams = _video_fps(src, Path(tmp) / f"{clip.stem}-gpu-{b}-{keyframes}", opts)
                    label = f"cuda fp16, batch {b}, " + ("every frame" if keyframes else "default keyframes")
                    rows.append(f"| {clip.stem} | {label} | {fps:.2f} | {fps / cpu_fps:.2f}x | {cams} |")
    return rows


if __name__ == "__main__":
    sys.exit(main())
