"""Split an imported real-frame folder into train/ and valid/ by whole clips (a fixed hash, no score involved).

    python tools/split_by_clip.py IMPORTED_DIR --out ROOT [--every 4]

ROOT/train and ROOT/valid then serve ``pitchcal train --data ROOT`` (valid/ is its default validation) and
``bench/real_frames.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pitchcal.datasets.kp32 import split_by_clip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--every", type=int, default=4, help="hold out about one clip in EVERY")
    args = ap.parse_args()
    clips = split_by_clip(args.src, args.out, args.every)
    for name, cs in clips.items():
        print(f"{name}: {len(cs)} clips: {' '.join(cs)}")


if __name__ == "__main__":
    main()
