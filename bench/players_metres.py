"""Players in metres from a calibrated video: how far `pitchcal video --every N` + `pitchcal project` land from the
truth, per camera source (measured, filled, interpolated), on synthetic sequences with true cameras.

    .venv/bin/python bench/players_metres.py [--seeds 0 1 2] [--every 5] [--shots 2] [--out /tmp/pitchcal-players]

Each sequence is rendered once (not timed), then calibrated by :func:`pitchcal.calibrate_video` with the default
Calibrator (the embedded model, CPU). Stand-in players stand on a 5 m grid over the pitch: the points each
frame's true camera sees inside the image (20 px margin) are projected to pixels with the true camera and back to
the pitch with the video's camera of that frame. Printed per source: frames, the median over frames of the
per-frame median error (m), and the share of frames whose median error is under 0.3 m and 1 m; frames without
a camera count as misses.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def frame_errors(true_cam, est_cam, wh, grid):  # noqa: ANN001, ANN201 - a bench script
    """Median metres error over the grid points the true camera sees, or None when it sees fewer than 5."""
    import numpy as np

    uv, front = true_cam.project(grid)
    m = 20
    vis = front & (uv[:, 0] > m) & (uv[:, 0] < wh[0] - m) & (uv[:, 1] > m) & (uv[:, 1] < wh[1] - m)
    if vis.sum() < 5:
        return None
    back = est_cam.image_to_pitch(uv[vis])[:, :2]
    err = np.linalg.norm(back - grid[vis, :2], axis=1)
    return float(np.median(np.where(np.isfinite(err), err, np.inf)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--shots", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/pitchcal-players"))
    args = ap.parse_args()

    import numpy as np

    import pitchcal
    from pitchcal.synth.sequence import SequenceConfig, read_sequence_truth, write_sequence

    gx, gy = np.meshgrid(np.arange(-50, 51, 5.0), np.arange(-30, 31, 5.0))
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    by_source: dict[str, list[float]] = {}
    cal = pitchcal.Calibrator()
    for seed in args.seeds:
        seq = args.out / f"seq{seed}_{args.shots}shots"
        if not (seq / "sequence.json").exists():
            write_sequence(seq, seed, SequenceConfig(shots=args.shots, shot_seconds=(2.0, 3.0), annotations=False))
        meta, truth = read_sequence_truth(seq)
        wh = tuple(meta["image_wh"])  # type: ignore[arg-type]
        vc = pitchcal.calibrate_video(seq / "sequence.mp4", args.out / f"run{seed}_every{args.every}",
                                      every=args.every, calibrator=cal)  # fmt: skip
        for f, true_cam in enumerate(truth):
            est = vc[f] if f in vc.series.cameras else None
            src = vc.source(f) if est is not None else "no camera"
            e = frame_errors(true_cam, est, wh, grid) if est is not None else None
            if est is None and frame_errors(true_cam, true_cam, wh, grid) is None:
                continue  # the true view sees too little of the grid: not a frame to judge
            by_source.setdefault(src, []).append(np.inf if e is None else e)
        print(f"seed {seed}: {len(truth)} frames, {len(vc)} with a line in cameras.jsonl", file=sys.stderr)
    print(f"| source (--every {args.every}, seeds {' '.join(map(str, args.seeds))}) | frames | median error m "
          "| frames < 0.3 m | frames < 1 m |")  # fmt: skip
    print("|---|---:|---:|---:|---:|")
    everything = [e for v in by_source.values() for e in v]
    for name, errs in sorted(by_source.items()) + [("all frames", everything)]:
        a = np.array(errs)
        med = float(np.median(a))
        print(f"| {name} | {len(a)} | {med:.3f} | {np.mean(a < 0.3):.1%} | {np.mean(a < 1.0):.1%} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
