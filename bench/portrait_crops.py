"""Portrait crops of synthetic broadcast frames: how well does the default Calibrator find their cameras?

    PYTHONPATH=src .venv/bin/python bench/portrait_crops.py [--seeds 515151 616161] [--frames 30] [--width 304]
        [--upscale 1 1.3333] [--markdown F]

Each synthetic 960x540 frame (``pitchcal.synth.render_frame``) is cropped about its centre to ``--width`` x 540,
optionally upscaled (1.3333: a 405x720 crop, as a real 406x720 portrait clip), and calibrated; its exact camera is
the frame's camera with the principal point moved to the crop's centre. Per frame, the median error over a grid of
image points on the pitch (the truth's ground points reprojected by both cameras, in the crop's pixels); a frame
without a camera counts as an error. Three settings side by side, in one process: the default (the tall frames'
own export of the model, :data:`pitchcal.pipeline.networks.TALL_INPUT_WH`, and the crop's own scale, 540 high:
``pitchcal.evidence.calibration_size``); the trained 480x270 input, the crop letterboxed in it (as before
d886a36); and that input with a calibration frame 960 wide (as before cf56d3e: a 304x540 crop upscaled 3.2x, by
setting ``pitchcal.poses.NARROW_ASPECT`` to 0).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import emit  # noqa: E402


@contextmanager
def width_sized() -> Iterator[None]:
    """Calibration frames 960 wide for every shape, as before cf56d3e."""
    import pitchcal.poses as poses

    saved = poses.NARROW_ASPECT
    poses.NARROW_ASPECT = 0.0
    try:
        yield
    finally:
        poses.NARROW_ASPECT = saved


@contextmanager
def trained_input(cal) -> Iterator[None]:  # noqa: ANN001
    """Every frame through the trained input (letterboxed), as before d886a36."""
    det = cal.detector
    saved = det.tall_input_wh
    det.tall_input_wh = None
    try:
        yield
    finally:
        det.tall_input_wh = saved


def crop_errors(cal, frames, width: int, upscale: float) -> tuple[np.ndarray, int, float]:  # noqa: ANN001
    """(per-frame median error px: inf without a camera or without pitch grid points in view; cameras; CPU s)."""
    from pitchcal import Camera

    errs = []
    found = 0
    t = time.process_time()
    for f in frames:
        h, w = f.image.shape[:2]
        x0 = (w - width) // 2
        d = f.camera.to_dict()
        d["principal_point"] = [f.camera.cx - x0, f.camera.cy]
        truth = Camera.from_dict(d)
        crop = np.ascontiguousarray(f.image[:, x0 : x0 + width])
        big = crop if upscale == 1 else cv2.resize(crop, (round(width * upscale), round(h * upscale)))
        r = cal.calibrate(big)
        if r.camera is None:
            errs.append(np.inf)
            continue
        found += 1
        cam = r.camera.rescaled((width, h), from_wh=(big.shape[1], big.shape[0]))
        gx, gy = np.meshgrid(np.linspace(5, width - 5, 10), np.linspace(5, h - 5, 12))
        g = truth.image_to_pitch(np.column_stack([gx.ravel(), gy.ravel()]))
        g = g[np.all(np.isfinite(g), axis=1)]
        g = g[(np.abs(g[:, 0]) < 60) & (np.abs(g[:, 1]) < 40)]
        if len(g) == 0:
            errs.append(np.inf)
            continue
        errs.append(float(np.median(np.linalg.norm(cam.pitch_to_image(g) - truth.pitch_to_image(g), axis=1))))
    return np.array(errs), found, time.process_time() - t


def _row(seed: str, size: str, label: str, e: np.ndarray, found: int, cpu: float) -> str:
    within = " / ".join(f"{(e <= t).mean():.2f}" for t in (2, 5, 10))
    return f"| {seed} | {size} | {label} | {found} of {len(e)} | {within} | {cpu:.1f} |"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[515151, 616161])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--width", type=int, default=304)
    ap.add_argument("--upscale", type=float, nargs="+", default=[1.0, 4 / 3])
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()

    from pitchcal import Calibrator
    from pitchcal.synth import render_frame

    cal = Calibrator()
    lines = [
        f"Portrait crops ({args.width}x540 of synthetic 960x540 frames, about the centre), the default Calibrator; "
        "a frame counts within t px when the median error over its pitch grid is.",
        "",
        "| seed | crop | model input, calibration frame | cameras | within 2 / 5 / 10 px | CPU s |",
        "|---|---|---|---|---|---|",
    ]
    settings = (("tall input, 540 high (default)", nullcontext, nullcontext),
                ("trained input, 540 high (before d886a36)", nullcontext, trained_input),
                ("trained input, 960 wide (before cf56d3e)", width_sized, trained_input))  # fmt: skip
    pooled: dict[str, list[tuple[np.ndarray, int, float]]] = {label: [] for label, _, _ in settings}
    for seed in args.seeds:
        frames = [render_frame(seed, i) for i in range(args.frames)]
        for up in args.upscale:
            size = f"{round(args.width * up)}x{round(540 * up)}"
            for label, frame, model in settings:
                with frame(), model(cal):
                    e, found, cpu = crop_errors(cal, frames, args.width, up)
                pooled[label].append((e, found, cpu))
                lines.append(_row(str(seed), size, label, e, found, cpu))
    for label, runs in pooled.items():
        e = np.concatenate([r[0] for r in runs])
        lines.append(_row("**all**", "", label, e, sum(r[1] for r in runs), sum(r[2] for r in runs)))
    emit(lines, args.markdown)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
