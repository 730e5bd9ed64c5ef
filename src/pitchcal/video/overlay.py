"""``overlay.mp4``: the processed frames with their stabilised pitch drawn on them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from pitchcal.draw import draw_caption, draw_pitch_overlay
from pitchcal.video.io import VideoWriter, iter_video
from pitchcal.video.records import StableFrame

__all__ = ["write_overlay_video"]


def write_overlay_video(
    input_path: str | Path, out_path: Path, frames: Sequence[StableFrame], every: int, fps: float
) -> None:
    """Re-decode the video and write the processed frames with their stabilised pitch drawn on them."""
    by_index = {f.index: f for f in frames}
    writer: VideoWriter | None = None
    try:
        for idx, _ts, img in iter_video(input_path, every):
            f = by_index.get(idx)
            if f is None:
                break
            if writer is None:
                writer = VideoWriter(out_path, fps, (img.shape[1], img.shape[0]))
            im = draw_pitch_overlay(img, f.camera) if f.camera is not None else img
            txt = f"frame {idx}  shot {f.shot}  {f.source}" + (
                f"  conf {f.confidence:.2f}" if f.camera else ""
            )
            writer.write(draw_caption(im, txt))
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
