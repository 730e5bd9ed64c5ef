"""Image pixels -> pitch metres per detection, with flags that say which answers not to trust, and the checks that
turn silent wrong answers (pixels of another image size, pixels taken for metres) into errors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH
from pitchcal.players.cameras import CameraSeries
from pitchcal.players.detections import Detections, PlayersInputError

__all__ = [
    "OFF_PITCH_MARGIN_M",
    "Projection",
    "check_metres",
    "check_pixels_fit",
    "inverse_points",
    "project_detections",
]

FloatArray = np.ndarray

OFF_PITCH_MARGIN_M = 5.0
"""A point further than this outside the touch or goal lines is flagged ``off_pitch``."""

METRES_SLACK_M = 50.0
"""Values further than this outside the pitch are not pitch metres (pixels, most likely)."""


@dataclass
class Projection:
    """Per detection: pitch metres and flags.

    Attributes:
        xyz: (N, 3) pitch metres (NaN: no answer). source: the camera used per row (``"measured"``, ``"filled"``,
            ``"interpolated"``, ``"camera"`` for a single camera, ``""`` for none). outside_image: the pixel
            lies outside the camera's image. off_pitch: the point has a camera but lands above the horizon or
            more than the margin outside the pitch. no_camera: the frame has no camera.
    """

    xyz: FloatArray
    source: list[str]
    outside_image: np.ndarray
    off_pitch: np.ndarray
    no_camera: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return np.all(np.isfinite(self.xyz), axis=1)


def _outside(uv: FloatArray, wh: tuple[int, int]) -> np.ndarray:
    fin = np.all(np.isfinite(uv), axis=1)
    out = (uv[:, 0] < 0) | (uv[:, 0] > wh[0]) | (uv[:, 1] < 0) | (uv[:, 1] > wh[1])
    return fin & out


def check_pixels_fit(uv: FloatArray, wh: tuple[int, int] | None) -> None:
    """Refuse pixels that cannot be the cameras' image size: over a third outside it, or all in its top-left quarter
    (a detector run on a downscaled copy). ``--image-size`` states the size and skips the check."""
    if wh is None:
        return
    fin = uv[np.all(np.isfinite(uv), axis=1)]
    n = len(fin)
    hint = "give --image-size WxH (the size of the frames the points were read from)"
    if n >= 10:
        k = int(_outside(fin, wh).sum())
        if k > n / 3:  # a tracker's feet are in the frame but for boxes cut by its border
            raise PlayersInputError(
                f"{k} of {n} points lie outside the cameras' {wh[0]}x{wh[1]} image: pixels of another size? {hint}"
            )
    if n >= 20 and fin[:, 0].max() <= 0.55 * wh[0] and fin[:, 1].max() <= 0.55 * wh[1]:
        raise PlayersInputError(
            f"all {n} points lie in the top-left quarter of the cameras' {wh[0]}x{wh[1]} image "
            f"(x up to {fin[:, 0].max():.0f}, y up to {fin[:, 1].max():.0f}): pixels of a smaller image? {hint}"
        )


def check_metres(xy: FloatArray, what: str, hint: str) -> None:
    """Refuse values that are not pitch metres (more than 10% of them far outside the pitch)."""
    fin = xy[np.all(np.isfinite(xy), axis=1)]
    if not len(fin):
        return
    hx, hy = SOCCERNET_PITCH.length / 2 + METRES_SLACK_M, SOCCERNET_PITCH.width / 2 + METRES_SLACK_M
    far = (np.abs(fin[:, 0]) > hx) | (np.abs(fin[:, 1]) > hy)
    if far.sum() > 0.1 * len(fin):
        raise PlayersInputError(
            f"{what} are not pitch metres ({int(far.sum())} of {len(fin)} beyond {hx:.0f} x {hy:.0f} m, x up to "
            f"{np.abs(fin[:, 0]).max():.0f}): {hint}"
        )


def _groups(det: Detections, single: bool) -> dict[int, np.ndarray]:
    if single or det.frame is None:
        return {0: np.arange(len(det))}
    order = np.argsort(det.frame, kind="stable")
    keys, starts = np.unique(det.frame[order], return_index=True)
    return {int(k): idx for k, idx in zip(keys, np.split(order, starts[1:]), strict=True)}


def project_detections(
    det: Detections,
    cameras: CameraSeries | Camera,
    z: float = 0.0,
    margin_m: float = OFF_PITCH_MARGIN_M,
) -> Projection:
    """Project every detection's pixel onto the plane ``z`` (0: the ground, where feet are) with its frame's camera.

    ``cameras``: one camera for all rows, or a :class:`CameraSeries` (the detections then need frames). Rescale
    the cameras first (:meth:`CameraSeries.rescaled`, :meth:`Camera.rescaled`) when the pixels are of another size.
    """
    n = len(det)
    single = isinstance(cameras, Camera)
    if not single and det.frame is None:
        raise PlayersInputError("the points have no frame column, needed with per-frame cameras")
    xyz = np.full((n, 3), np.nan)
    source = [""] * n
    outside = np.zeros(n, bool)
    no_cam = np.zeros(n, bool)
    for frame, idx in _groups(det, single).items():
        cam = cameras if isinstance(cameras, Camera) else cameras.get(frame)
        if cam is None:
            no_cam[idx] = True
            continue
        src = "camera" if isinstance(cameras, Camera) else cameras.source(frame)
        for i in idx:
            source[i] = src
        uv = det.uv[idx]
        outside[idx] = _outside(uv, cam.image_wh)
        xyz[idx] = cam.image_to_pitch(uv, z=z)
    hx, hy = SOCCERNET_PITCH.length / 2 + margin_m, SOCCERNET_PITCH.width / 2 + margin_m
    has_uv = np.all(np.isfinite(det.uv), axis=1)
    with np.errstate(invalid="ignore"):
        off = ~(np.abs(xyz[:, 0]) <= hx) | ~(np.abs(xyz[:, 1]) <= hy)
    off &= ~no_cam & has_uv
    return Projection(xyz, source, outside, off, no_cam & has_uv)


def inverse_points(
    xy: FloatArray, zc: FloatArray, frames: np.ndarray | None, cameras: CameraSeries | Camera
) -> FloatArray:
    """Pitch metres (N, 2) at heights ``zc`` (N,) -> (N, 2) image pixels with each row's camera (NaN: none)."""
    check_metres(xy, "the points' x, y", "pixels? project them without --inverse")
    out = np.full((len(xy), 2), np.nan)
    world = np.column_stack([xy, np.where(np.isfinite(zc), zc, 0.0)])
    if isinstance(cameras, Camera):
        return cameras.pitch_to_image(world)
    if frames is None:
        raise PlayersInputError("the points have no frame column, needed with per-frame cameras")
    for f in np.unique(frames):
        cam = cameras.get(int(f))
        if cam is not None:
            sel = frames == f
            out[sel] = cam.pitch_to_image(world[sel])
    return out
