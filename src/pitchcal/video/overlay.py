"""``overlay.mp4``: the processed frames with their stabilised pitch drawn on them."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from pitchcal.draw import draw_caption, draw_pitch_overlay
from pitchcal.video.io import VideoWriter, iter_video
from pitchcal.video.records import StableFrame

__all__ = ["write_overlay_video"]


def write_overlay_video(
    input_path: str | Path,
    out_path: Path,
    frames: Sequence[StableFrame],
    every: int,
    fps: float,
    images: Iterable[tuple[int, float, np.ndarray]] | None = None,
) -> None:
    """Write the processed frames with their stabilised pitch drawn on them, at their source timestamps.

    Args:
        images: the frames as ``(index, timestamp_s, BGR image)`` (a :class:`~pitchcal.video.io.VideoReader`
            pass); None decodes ``input_path`` (every ``every``-th frame). It stops at the first frame that is not
            in ``frames``.
    """
    by_index = {f.index: f for f in frames}
    writer: VideoWriter | None = None
    t0: float | None = None
    try:
        for idx, ts, img in images if images is not None else iter_video(input_path, every):
            f = by_index.get(idx)
            if f is None:
                break
            if writer is None:
                writer, t0 = VideoWriter(out_path, fps, (img.shape[1], img.shape[0])), ts
            im = draw_pitch_overlay(img, f.camera) if f.camera is not None else img
            txt = f"frame {idx}  shot {f.shot}  {f.source}" + (
                f"  conf {f.confidence:.2f}" if f.camera else ""
            )
            # the source's times: a variable frame rate keeps its timing, --every's frames last every frames
            writer.write(draw_caption(im, txt), timestamp_s=ts - (t0 or 0.0))
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
