"""Images the direct model pass gives no camera: how often does the flip test's mirrored pass give them one?

    PYTHONPATH=src .venv/bin/python bench/flip_no_camera.py [--synthetic 200] [--clip-step 5]

Calibrates each image twice, without the flip test (``Calibrator(flip_test=False)``) and with it on every image
(``flip_below=1``), and counts, by the direct pass's failure reason, the images without a camera and those the
mirrored pass gave one. Images: synthetic frames (seed 990001), every real-kp32 frame (resized to 960x540), and
every ``--clip-step``-th frame of the real clips with views without a pitch (close-ups, crowds, a portrait crop,
an old mixed broadcast). Why: the adaptive flip test skips the mirror for images whose direct pass found too few
keypoints for a camera (``TOO_FEW_POINTS``), which are most frames of such views.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
CLIPS = ("liverpool_brighton_mixed", "por_usa_wc2014_closeups", "dynamo_kyiv_pitchside_night", "barca_alaves_tight",
         "arsenal_spurs_2021_vertical", "barca_getafe_2007_mixed")  # fmt: skip


def images(synthetic: int, clip_step: int) -> Iterator[tuple[str, np.ndarray]]:
    from pitchcal.synth import render_frame

    for i in range(synthetic):
        yield "synthetic", render_frame(990001, i).image
    for p in sorted(DATA.glob("real-kp32/*/images/*.jpg")):
        yield "real-kp32", cv2.resize(cv2.imread(str(p)), (960, 540), interpolation=cv2.INTER_AREA)
    for c in CLIPS:
        cap = cv2.VideoCapture(str(DATA / "real-clips" / f"{c}.mp4"))
        i = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            if i % clip_step == 0:
                yield "real clips", img
            i += 1
        cap.release()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--synthetic", type=int, default=200)
    ap.add_argument("--clip-step", type=int, default=5)
    args = ap.parse_args()
    from pitchcal import Calibrator

    direct, mirrored = Calibrator(flip_test=False), Calibrator(flip_below=1.0)
    seen: Counter[str] = Counter()
    none: dict[str, Counter[str]] = {}
    rescued: dict[str, Counter[str]] = {}
    batch: list[tuple[str, np.ndarray]] = []

    def flush() -> None:
        imgs = [im for _, im in batch]
        for (kind, _), a, b in zip(batch, direct.calibrate_batch(imgs), mirrored.calibrate_batch(imgs), strict=True):
            seen[kind] += 1
            if a.camera is None:
                reason = (a.reason or "unknown").split(":")[0]
                none.setdefault(kind, Counter())[reason] += 1
                if b.camera is not None:
                    rescued.setdefault(kind, Counter())[reason] += 1
                    print(f"  {kind}: {reason} rescued, confidence {b.confidence:.3f}", file=sys.stderr)
        batch.clear()

    for item in images(args.synthetic, args.clip_step):
        batch.append(item)
        if len(batch) == 4:
            flush()
    if batch:
        flush()
    print("| images | count | no camera from the direct pass | of them TOO_FEW_POINTS (rescued by the mirror) "
          "| other reasons (rescued) |")  # fmt: skip
    print("|---|---|---|---|---|")
    for kind, n in seen.items():
        nc, rs = none.get(kind, Counter()), rescued.get(kind, Counter())
        tfp, tfp_r = nc["TOO_FEW_POINTS"], rs["TOO_FEW_POINTS"]
        other, other_r = sum(nc.values()) - tfp, sum(rs.values()) - tfp_r
        print(f"| {kind} | {n} | {sum(nc.values())} | {tfp} ({tfp_r}) | {other} ({other_r}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
