"""Frame counts of real clips: header vs decoded, and what ``pitchcal video`` and random cuts of each clip do.

    .venv/bin/python bench/video_frame_counts.py [--clips ../shared/data/real-clips] [--every 100] [--cuts 20]
        [--markdown bench/results/video_frame_counts.md]

Per clip: the header's frame count (FFmpeg's ``nb_frames``, and OpenCV's ``CAP_PROP_FRAME_COUNT``, which the
truncation check used to trust), the frames PyAV decodes (:class:`pitchcal.video.VideoReader`, the edit list
applied), the frames OpenCV's own FFmpeg build decodes (a second decoder; ffprobe where installed), then
``pitchcal video CLIP --every N`` run as a user runs it (exit code, whether it warned, ``truncated``), and
``--cuts`` copies of the clip cut at random byte offsets, each read by the :class:`VideoReader`: how many kept
frames with the damage reported (the exit 3 of ``pitchcal video``), how many could not be located (exit 1), and
how many ended otherwise (a missed cut or an exception: must be 0). "every frame": ``process_video`` on
every frame with a detector that finds no camera (a full run's decoding and truncation verdict, without the
model's time). The clips are read in place, never copied
into the repository; the cut copies live in a temp folder.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from _report import emit  # noqa: E402
from pitchcal.video import VideoError, VideoReader, probe_video  # noqa: E402

CLIPS = REPO.parent / "shared" / "data" / "real-clips"


def _opencv_counts(path: Path) -> tuple[int, int]:
    """(OpenCV's header count, the frames OpenCV decodes)."""
    cap = cv2.VideoCapture(str(path))
    header = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    n = 0
    while cap.grab():
        n += 1
    cap.release()
    return header, n


def _ffprobe_count(path: Path) -> str:
    if shutil.which("ffprobe") is None:
        return "n/a"
    out = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-count_frames", "-show_entries",
                          "stream=nb_read_frames", "-of", "csv=p=0", str(path)], capture_output=True, text=True)  # fmt: skip
    return out.stdout.strip() or "?"


def _cli(path: Path, every: int, out: Path) -> tuple[int, bool, bool | None]:
    """``pitchcal video`` on the clip: (exit code, a warning printed, summary's truncated)."""
    r = subprocess.run([sys.executable, "-m", "pitchcal", "video", str(path), "--out", str(out), "--every", str(every)],
                       capture_output=True, text=True)  # fmt: skip
    summary = out / "summary.json"
    truncated = json.loads(summary.read_text())["truncated"] if summary.exists() else None
    return r.returncode, "warning" in (r.stdout + r.stderr), truncated


def _no_camera_run(path: Path, out: Path) -> bool:
    """``process_video`` on every frame with a detector that finds no camera (the decoding and the truncation
    verdict of a full run, without the model's time): its ``truncated``."""
    from pitchcal.video import FrameCalibration, process_video

    def detect(imgs: list) -> list:
        return [FrameCalibration(-1, None, 0.0, None, "NONE") for _ in imgs]

    return process_video(path, out, detect, batch=32).truncated


def _cuts(path: Path, n: int, tmp: Path, seed: int = 0) -> tuple[int, int, int]:
    """(damage reported with frames kept, no frame locatable, anything else) over ``n`` random cuts."""
    data = path.read_bytes()
    rng = random.Random(seed)
    kept = none = other = 0
    cut = tmp / f"cut{path.suffix}"
    for _ in range(n):
        cut.write_bytes(data[: rng.randrange(1, len(data))])
        try:
            reader = VideoReader(cut)
            for _ in reader.frames(every=10**9):
                pass
        except VideoError:
            none += 1
            continue
        except Exception:  # noqa: BLE001 - counted: the figure must be 0
            other += 1
            continue
        kept, other = (kept + 1, other) if reader.truncated else (kept, other + 1)
    return kept, none, other


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=Path, default=CLIPS)
    ap.add_argument("--every", type=int, default=100, help="pitchcal video --every (0: skip the runs)")
    ap.add_argument("--cuts", type=int, default=20, help="random cuts per clip")
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args()
    lines = [
        "| clip | header (FFmpeg) | header (OpenCV) | PyAV decodes | OpenCV decodes | ffprobe | damage | "
        f"`pitchcal video --every {args.every}`: exit, warning, truncated | every frame: truncated | cuts: kept+reported / "
        "not locatable / other |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        for clip in sorted(args.clips.glob("*.mp4")):
            info = probe_video(clip)
            reader = VideoReader(clip, info)
            for _ in reader.frames(every=10**9):
                pass
            cv_header, cv_decoded = _opencv_counts(clip)
            run = "skipped"
            if args.every > 0:
                code, warned, truncated = _cli(clip, args.every, tmp / clip.stem)
                run = f"{code}, {'yes' if warned else 'no'}, {truncated}"
            every_frame = _no_camera_run(clip, tmp / f"{clip.stem}-all")
            k, n, o = _cuts(clip, args.cuts, tmp) if args.cuts > 0 else (0, 0, 0)
            lines.append(
                f"| {clip.name} | {info.frame_count} | {cv_header} | {reader.decoded} | {cv_decoded} | "
                f"{_ffprobe_count(clip)} | {reader.damage or 'none'} | {run} | {every_frame} | {k} / {n} / {o} |"
            )
            print(lines[-1], flush=True)
    emit(lines, args.markdown)


if __name__ == "__main__":
    main()
