"""Make ``src/pitchcal/data/broadcast_poses.npz``: the compact real pose table of the synthetic camera sampler.

Reads ``../shared/data/broadcast-cameras-sn23.jsonl`` (2,444 real SoccerNet broadcast cameras at 960 x 540),
drops implausible calibrations (outliers of the source set: focal, tilt, roll or position out of range) and
cameras that fail the sampler's own view checks, and stores pan, tilt, roll, position and focal as float32.

    .venv/bin/python tools/make_pose_table.py [--src PATH] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np

from pitchcal.camera import Camera
from pitchcal.synth.cameras import POSE_COLUMNS, REFERENCE_WH, CameraSamplerConfig, camera_acceptable

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SRC = ROOT.parent / "shared" / "data" / "broadcast-cameras-sn23.jsonl"
DEFAULT_OUT = ROOT / "src" / "pitchcal" / "data" / "broadcast_poses.npz"

# plausible broadcast cameras (the source set holds a few failed calibrations far outside these)
FOCAL_RANGE_PX = (300.0, 12000.0)
TILT_RANGE_DEG = (50.0, 100.0)
MAX_ABS_ROLL_DEG = 10.0
Z_RANGE_M = (-80.0, -2.0)
MAX_ABS_XY_M = (160.0, 200.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--src", type=Path, default=DEFAULT_SRC)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    rows = [json.loads(line) for line in args.src.read_text().splitlines() if line.strip()]
    cfg = CameraSamplerConfig()
    kept: list[list[float]] = []
    reasons: dict[str, int] = {}
    for r in rows:
        pan, tilt, roll = r["pan_degrees"], r["tilt_degrees"], r["roll_degrees"]
        x, y, z = r["position_meters"]
        f = r["x_focal_length"]
        if not (FOCAL_RANGE_PX[0] <= f <= FOCAL_RANGE_PX[1]):
            reasons["focal"] = reasons.get("focal", 0) + 1
            continue
        if not (TILT_RANGE_DEG[0] <= tilt <= TILT_RANGE_DEG[1]) or abs(roll) > MAX_ABS_ROLL_DEG:
            reasons["angles"] = reasons.get("angles", 0) + 1
            continue
        if not (Z_RANGE_M[0] <= z <= Z_RANGE_M[1]) or abs(x) > MAX_ABS_XY_M[0] or abs(y) > MAX_ABS_XY_M[1]:
            reasons["position"] = reasons.get("position", 0) + 1
            continue
        cam = Camera.from_pan_tilt_roll(pan, tilt, roll, (x, y, z), f, REFERENCE_WH)
        if not camera_acceptable(cam, REFERENCE_WH, cfg):
            reasons["view"] = reasons.get("view", 0) + 1
            continue
        kept.append([pan, tilt, roll, x, y, z, f])
    table = np.asarray(kept, dtype=np.float32)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, poses=table, columns=np.array(POSE_COLUMNS))
    logging.info(
        "kept %d of %d poses (dropped: %s) -> %s (%d bytes)",
        len(table),
        len(rows),
        reasons,
        args.out,
        args.out.stat().st_size,
    )


if __name__ == "__main__":
    main()
