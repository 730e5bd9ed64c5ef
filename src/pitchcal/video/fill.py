"""A low-agreement shot without a consensus: the per-frame cameras kept, the other frames filled from them."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pitchcal.geometry.rotations import interpolate_rotation
from pitchcal.video.config import VideoConfig
from pitchcal.video.cuts import view_displacement_px
from pitchcal.video.records import FrameCalibration, StableFrame

__all__ = ["fill_from_neighbours"]


def fill_from_neighbours(
    results: Sequence[FrameCalibration], image_wh: tuple[int, int], config: VideoConfig, shot_id: int
) -> list[StableFrame]:
    """Per-frame cameras kept; a frame without one gets the interpolation of its previous and next plausible
    (``plausible_confidence``) measured frames when those two agree (view displacement under ``outlier_px``),
    else the nearer one's camera. A shot without a plausible camera gets no fills (nothing to fill from: its
    frames keep their own cameras or none; :func:`pitchcal.video.shots.stabilise_shot` does not smooth it)."""
    meas = [
        i
        for i, r in enumerate(results)
        if r.camera is not None and r.confidence >= config.plausible_confidence
    ]
    thr = config.outlier_px * image_wh[0] / 960.0
    out = []
    for i, r in enumerate(results):
        if r.camera is not None:
            out.append(StableFrame(r.index, r.timestamp, r.camera, r.confidence, shot_id, "measured", None))
            continue
        if not meas:
            out.append(StableFrame(r.index, r.timestamp, None, 0.0, shot_id, "none", r.reason))
            continue
        k = int(np.searchsorted(meas, i))
        prev = meas[k - 1] if k > 0 else None
        nxt = meas[k] if k < len(meas) else None
        if prev is not None and nxt is not None:
            a, b = results[prev], results[nxt]
            assert a.camera is not None and b.camera is not None
            if view_displacement_px(a.camera, b.camera, image_wh) < thr:
                u = (i - prev) / (nxt - prev)
                rot = interpolate_rotation(a.camera.rotation, b.camera.rotation, u)
                fi = math.exp((1 - u) * math.log(a.camera.fx) + u * math.log(b.camera.fx))
                near = a if u <= 0.5 else b
                assert near.camera is not None
                cam = replace(
                    near.camera, fx=fi, fy=fi * near.camera.fy / near.camera.fx, rotation=rot,
                    position=(1 - u) * a.camera.position + u * b.camera.position,
                )  # fmt: skip
                conf = (1 - u) * a.confidence + u * b.confidence
                out.append(StableFrame(r.index, r.timestamp, cam, config.filled_confidence * conf, shot_id, "filled",
                                       r.reason))  # fmt: skip
                continue
        cands = [j for j in (prev, nxt) if j is not None]
        j = min(cands, key=lambda j: (abs(j - i), -results[j].confidence))
        src = results[j]
        out.append(StableFrame(r.index, r.timestamp, src.camera, config.filled_confidence * src.confidence, shot_id,
                               "filled", r.reason))  # fmt: skip
    return out
