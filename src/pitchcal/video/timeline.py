"""``timeline.png``: what the video run did, frame by frame, on one page.

Four rows against time: each frame's confidence (per-frame and stabilised), the camera's jitter (the second
difference of the projected pitch, :func:`pitchcal.video.second_difference_px`, per-frame and stabilised), the
shots (alternating bands, the unreliable ones hatched) and where a frame's camera came from (measured, filled,
an outlier replaced, none). matplotlib draws it without pyplot (no global figure state, safe in threads); without
matplotlib installed the timeline is skipped with one warning.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.video.metrics import second_difference_px
from pitchcal.video.records import FrameCalibration, Shot, StableFrame

log = logging.getLogger(__name__)

__all__ = ["write_timeline"]

_SOURCES = (("measured", "#2a7"), ("filled", "#e90"), ("outlier", "#c33"), ("none", "#999"))


def _source_of(f: StableFrame) -> str:
    if f.camera is None:
        return "none"
    if f.source == "filled" and f.reason == "outlier":
        return "outlier"
    return "filled" if f.source == "filled" else "measured"


def write_timeline(
    path: str | Path,
    frames: Sequence[StableFrame],
    results: Sequence[FrameCalibration],
    shots: Sequence[Shot],
    image_wh: tuple[int, int],
    fps: float,
) -> bool:
    """Draw the run's timeline into ``path`` (PNG). ``frames`` and ``results`` are in the same order, ``shots``
    index into it. Returns False (and draws nothing) when matplotlib is not installed or there are no frames."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        log.warning("matplotlib is not installed: no timeline.png (pip install matplotlib)")
        return False
    if not frames:
        return False
    rate = fps if fps and fps > 0 else 25.0
    t = np.array([f.timestamp if f.timestamp is not None else f.index / rate for f in frames], dtype=float)
    shot_of = [f.shot for f in frames]
    fig = Figure(figsize=(12, 6.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": [3, 3, 1, 1]})
    ax[0].plot(t, [r.confidence if r.camera is not None else np.nan for r in results], ".", ms=3, color="#888",
               label="per-frame")  # fmt: skip
    ax[0].plot(t, [f.confidence if f.camera is not None else np.nan for f in frames], "-", lw=1.2, color="#16c",
               label="stabilised")  # fmt: skip
    ax[0].set_ylim(-0.02, 1.02)
    ax[0].set_ylabel("confidence")
    ax[0].legend(loc="lower left", fontsize=8, ncol=2)
    j_raw = second_difference_px([r.camera for r in results], shot_of, image_wh)
    j_stab = second_difference_px([f.camera for f in frames], shot_of, image_wh)
    ax[1].plot(t, np.maximum(j_raw, 0.01), ".", ms=3, color="#888", label="per-frame")
    ax[1].plot(t, np.maximum(j_stab, 0.01), "-", lw=1.2, color="#16c", label="stabilised")
    ax[1].set_yscale("log")
    ax[1].set_ylabel("jitter px")
    ax[1].legend(loc="upper left", fontsize=8, ncol=2)
    _draw_shots(ax[2], shots, t)
    for k, (name, colour) in enumerate(_SOURCES):
        sel = [i for i, f in enumerate(frames) if _source_of(f) == name]
        ax[3].scatter(t[sel], np.full(len(sel), k), s=6, marker="|", color=colour)
    ax[3].set_yticks(range(len(_SOURCES)), [n for n, _ in _SOURCES], fontsize=7)
    ax[3].set_ylim(-0.7, len(_SOURCES) - 0.3)
    ax[3].set_xlabel("time s")
    fig.suptitle(f"{len(frames)} frames, {len(shots)} shots; jitter = |p(t-1) - 2p(t) + p(t+1)| of the pitch grid",
                 fontsize=9)  # fmt: skip
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.93, hspace=0.15)
    fig.savefig(str(path))
    return True


def _draw_shots(ax: Any, shots: Sequence[Shot], t: np.ndarray) -> None:
    """Alternating bands per shot, labelled with its smoothing; unreliable shots hatched."""
    for s in shots:
        if s.stop <= s.start:
            continue
        a, b = t[s.start], t[min(s.stop, len(t)) - 1]
        ax.axvspan(a, b + (t[1] - t[0] if len(t) > 1 else 1.0), color="#cde" if s.id % 2 == 0 else "#9bd",
                   hatch=None if s.reliable else "//", alpha=0.8)  # fmt: skip
        ax.text((a + b) / 2, 0.5, f"{s.id}: {s.smoothing.split(':')[0]}", ha="center", va="center", fontsize=7)
    ax.set_yticks([])
    ax.set_ylabel("shots")
