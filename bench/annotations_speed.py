"""Speed of the annotation pipeline: images per second over the dev annotations (one process).

Usage: ``.venv/bin/python bench/annotations_speed.py [--gt ../shared/data/sn22-dev/gt] [--repeat 1]``
The full SoccerNet set is about 25k images; ``pitchcal keypoints --workers N`` divides the time by about N.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from pitchcal.annotations import derive, load_annotation

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gt", type=Path, default=ROOT.parent / "shared" / "data" / "sn22-dev" / "gt")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    files = sorted(args.gt.glob("*.json"))
    if not files:
        print(f"no annotations under {args.gt}", file=sys.stderr)
        return 1
    anns = [load_annotation(f) for f in files]
    times = []
    for a in anns * args.repeat:
        t0 = time.perf_counter()
        derive(a)
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1000
    total = t.sum() / 1000
    print(f"{len(t)} images in {total:.1f} s: {len(t) / total:.1f} images/s (one process)")
    print(
        f"ms/image: mean {t.mean():.1f}, median {np.median(t):.1f}, p90 {np.percentile(t, 90):.1f}, max {t.max():.1f}"
    )
    print(f"25k images: about {25000 * t.mean() / 1000 / 60:.0f} min on one core")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
