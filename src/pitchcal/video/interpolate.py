"""A camera for the frames between calibrated ones: ``--every N`` runs and short gaps, interpolated per shot.

A tracker gives detections on every frame while ``pitchcal video --every 5`` calibrates one frame in five; without
a camera the other four frames' detections have no metres. Between two cameras of the same shot (a tripod head
panning, tilting and zooming smoothly) the camera in between is well approximated in its own parameters: the
rotation on the sphere (slerp), the focal length log-linearly (zoom is multiplicative), the position linearly
(fixed in a stabilised shot, so only jitter moves it). The lens distortion and principal point are the nearer
camera's. Gaps longer than ``max_gap`` frames, gaps across a cut and gaps next to a frame known to have no
camera are left empty: there the motion is not known well enough to guess.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from pitchcal.camera import Camera
from pitchcal.geometry.rotations import interpolate_rotation

__all__ = ["MAX_GAP", "interpolate_camera", "interpolate_cameras"]

MAX_GAP = 12
"""Default longest gap filled, in frames (about half a second at 25 fps; ``--every`` up to 12)."""

CUT_VIEW_FRACTION = 0.25
"""Two cameras without shot ids whose views differ by more than this share of the image width are taken to be
of different shots (a cut the records do not mark)."""

Records = Mapping[int, tuple[Camera | None, dict[str, Any]]]


def interpolate_camera(a: Camera, b: Camera, u: float) -> Camera:
    """The camera a fraction ``u`` (0 = ``a``, 1 = ``b``) of the way from ``a`` to ``b``.

    Rotation by slerp, focal lengths log-linear, position linear; principal point and distortion of the nearer.
    """
    rot = interpolate_rotation(a.rotation, b.rotation, u)
    near = a if u <= 0.5 else b
    fx = math.exp((1 - u) * math.log(a.fx) + u * math.log(b.fx))
    fy = math.exp((1 - u) * math.log(a.fy) + u * math.log(b.fy))
    pos = (1 - u) * np.asarray(a.position) + u * np.asarray(b.position)
    return replace(near, fx=fx, fy=fy, rotation=rot, position=pos)


def _same_shot(ra: dict[str, Any], rb: dict[str, Any], a: Camera, b: Camera) -> bool:
    """Whether two records belong to one shot: their shot ids when both have one, else views that overlap."""
    sa, sb = ra.get("shot"), rb.get("shot")
    if sa is not None and sb is not None:
        return bool(sa == sb)
    from pitchcal.video.cuts import view_displacement_px

    wh = a.image_wh
    return bool(view_displacement_px(a, b, wh) < CUT_VIEW_FRACTION * wh[0])


def interpolate_cameras(
    records: Records, max_gap: int = MAX_GAP
) -> dict[int, tuple[Camera | None, dict[str, Any]]]:
    """``records`` (frame index -> (camera or None, record), as :func:`pitchcal.video.read_cameras_jsonl` reads
    them) with the frames missing between two cameras of one shot added, when the two are at most ``max_gap``
    frames apart.

    An added frame's record: ``{"index", "camera", "source": "interpolated", "shot", "confidence",
    "interpolated_from": [a, b]}``, its confidence the lower of the two ends'. Frames present in ``records``
    (a null camera included) are never changed.
    """
    out = dict(records)
    frames = sorted(records)
    for fa, fb in zip(frames, frames[1:], strict=False):
        gap = fb - fa
        if gap <= 1 or gap > max_gap:
            continue
        (ca, ra), (cb, rb) = records[fa], records[fb]
        if ca is None or cb is None or not _same_shot(ra, rb, ca, cb):
            continue
        conf = min(float(ra.get("confidence") or 0.0), float(rb.get("confidence") or 0.0))
        for f in range(fa + 1, fb):
            cam = interpolate_camera(ca, cb, (f - fa) / gap)
            rec = {
                "index": f,
                "camera": None,  # the camera object travels beside the record; to_dict() only on writing
                "source": "interpolated",
                "shot": ra.get("shot"),
                "confidence": round(conf, 4),
                "interpolated_from": [fa, fb],
            }
            out[f] = (cam, rec)
    return out
