"""Camera sampler: real SoccerNet broadcast poses resampled with jitter, plus a share of other views.

The real distribution is the 2,444 cameras of ``broadcast-cameras-sn23.jsonl`` (pan, tilt, roll, position,
focal at 960 x 540). The compact pose table that the sampler needs ships with the package
(:mod:`pitchcal.poses`). A broadcast camera is one real pose
plus small independent jitter on each parameter, so the correlations between parameters (a high camera looks
down more, a far one zooms in more) are those of the real set; a random mirror ``x -> -x`` (pan and roll change
sign) doubles the variety without changing the focal or height distribution.

Other views (a configurable share): behind the goal, a high tactical camera, close-ups (a real pose zoomed in);
and, with its own share, high wide scouting-feed views (a wide lens high in the stand, most of the pitch in view).
Optional mild radial distortion. A camera is kept only when enough of the pitch is in view.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH
from pitchcal.polylines import project_polylines
from pitchcal.poses import POSE_COLUMNS, REFERENCE_WH, load_pose_table

FloatArray = np.ndarray

logger = logging.getLogger(__name__)

__all__ = [
    "POSE_COLUMNS",
    "REFERENCE_WH",
    "CameraSamplerConfig",
    "ViewKind",
    "camera_from_look_at",
    "load_pose_table",
    "pitch_coverage",
    "sample_camera",
]


class ViewKind(str, Enum):
    """Where a synthetic camera comes from."""

    BROADCAST = "broadcast"
    BEHIND_GOAL = "behind_goal"
    TACTICAL = "tactical"
    CLOSE_UP = "close_up"
    HIGH_WIDE = "high_wide"


@dataclass(frozen=True)
class CameraSamplerConfig:
    """How cameras are drawn.

    Attributes:
        other_views_share: probability of a non-broadcast view (split evenly between behind-goal, tactical and
            close-up); 0 gives the real broadcast distribution only.
        high_wide_share: probability of a high, wide scouting-feed view (25-45 m up, 6-46 m behind the near touch
            line, horizontal field of view 60-95 deg, half to all of the pitch in view), drawn before and
            independently of ``other_views_share`` (the other kinds keep their relative shares); 0 and
            ``other_views_share = 0`` give the real broadcast distribution only.
        distortion_prob: probability of mild radial distortion.
        distortion_max: largest relative radial displacement at the image corner (|k1| r_corner^2), e.g. 0.015.
        min_pitch_fraction: share of the image (coarse grid) whose ray must hit the pitch (+2 m margin).
        min_classes: fewest marking classes the metric must see.
        jitter_*: standard deviations of the jitter added to a real pose.
        mirror: mirror a real pose x -> -x with probability 0.5.
    """

    other_views_share: float = 0.15
    high_wide_share: float = 0.12
    distortion_prob: float = 0.2
    distortion_max: float = 0.015
    min_pitch_fraction: float = 0.25
    min_classes: int = 2
    jitter_pan_deg: float = 1.5
    jitter_tilt_deg: float = 0.6
    jitter_roll_deg: float = 0.15
    jitter_xy_m: float = 1.0
    jitter_z_m: float = 0.5
    jitter_log_focal: float = 0.05
    mirror: bool = True
    max_tries: int = 200


def camera_from_look_at(
    position: FloatArray, target: FloatArray, focal: float, roll_deg: float = 0.0, image_wh=REFERENCE_WH
) -> Camera:
    """A camera at ``position`` (3,) looking at ``target`` (3,) world metres.

    The optical axis in world coordinates is ``(sin p sin t, -cos p sin t, cos t)`` for pan p and tilt t
    (:func:`pitchcal.camera.rotation_from_pan_tilt_roll`), so ``t = acos(d_z)``, ``p = atan2(d_x, -d_y)``.
    """
    d = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    d /= np.linalg.norm(d)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(d[2])))))
    pan = math.degrees(math.atan2(float(d[0]), float(-d[1])))
    return Camera.from_pan_tilt_roll(pan, tilt, roll_deg, position, focal, image_wh)


def pitch_coverage(
    camera: Camera, image_wh: tuple[int, int], grid: tuple[int, int] = (32, 18), margin_m: float = 2.0
) -> float:
    """Share of a coarse pixel grid whose viewing ray hits the ground inside the pitch (+ margin)."""
    w, h = image_wh
    gu = (np.arange(grid[0]) + 0.5) * w / grid[0]
    gv = (np.arange(grid[1]) + 0.5) * h / grid[1]
    uu, vv = np.meshgrid(gu, gv)
    pts = camera.image_to_pitch(np.column_stack([uu.ravel(), vv.ravel()]))
    hl = SOCCERNET_PITCH.length / 2 + margin_m
    hw = SOCCERNET_PITCH.width / 2 + margin_m
    with np.errstate(invalid="ignore"):
        inside = (np.abs(pts[:, 0]) <= hl) & (np.abs(pts[:, 1]) <= hw)
    return float(np.mean(inside))


def _jittered_broadcast(rng: np.random.Generator, cfg: CameraSamplerConfig, zoom: float = 1.0) -> Camera:
    table = load_pose_table()
    pan, tilt, roll, x, y, z, f = table[int(rng.integers(len(table)))]
    pan += rng.normal(0.0, cfg.jitter_pan_deg)
    tilt += rng.normal(0.0, cfg.jitter_tilt_deg)
    roll += rng.normal(0.0, cfg.jitter_roll_deg)
    x += rng.normal(0.0, cfg.jitter_xy_m)
    y += rng.normal(0.0, cfg.jitter_xy_m)
    z += rng.normal(0.0, cfg.jitter_z_m)
    f *= math.exp(rng.normal(0.0, cfg.jitter_log_focal)) * zoom
    if cfg.mirror and rng.random() < 0.5:  # x -> -x: R' = S R S with S = diag(-1, 1, 1)
        pan, roll, x = -pan, -roll, -x
    return Camera.from_pan_tilt_roll(pan, tilt, roll, (x, y, z), f, REFERENCE_WH)


def _to_size(camera: Camera, image_wh: tuple[int, int]) -> Camera:
    """The same view for another image size: focal scaled by the width ratio, square pixels, centred."""
    if image_wh == REFERENCE_WH:
        return camera
    k = image_wh[0] / REFERENCE_WH[0]
    return Camera(
        camera.fx * k,
        camera.fy * k,
        image_wh[0] / 2,
        image_wh[1] / 2,
        camera.rotation,
        camera.position,
        camera.distortion,
    )


def _hfov_focal(hfov_deg: float) -> float:
    return REFERENCE_WH[0] / 2 / math.tan(math.radians(hfov_deg) / 2)


def _behind_goal(rng: np.random.Generator) -> Camera:
    s = 1.0 if rng.random() < 0.5 else -1.0
    hl = SOCCERNET_PITCH.length / 2
    pos = np.array([s * (hl + rng.uniform(6.0, 35.0)), rng.normal(0.0, 10.0), -rng.uniform(5.0, 22.0)])
    target = np.array([s * rng.uniform(15.0, 45.0), rng.normal(0.0, 8.0), 0.0])
    return camera_from_look_at(pos, target, _hfov_focal(rng.uniform(30.0, 75.0)), rng.normal(0.0, 0.5))


def _tactical(rng: np.random.Generator) -> Camera:
    hw = SOCCERNET_PITCH.width / 2
    pos = np.array([rng.normal(0.0, 8.0), hw + rng.uniform(20.0, 55.0), -rng.uniform(22.0, 50.0)])
    target = np.array([rng.normal(0.0, 12.0), rng.uniform(-12.0, 8.0), 0.0])
    return camera_from_look_at(pos, target, _hfov_focal(rng.uniform(45.0, 85.0)), rng.normal(0.0, 0.3))


def _high_wide(rng: np.random.Generator) -> Camera:
    """A scouting-feed camera high in the main stand with a wide lens: most of the pitch in view."""
    hl, hw = SOCCERNET_PITCH.length / 2, SOCCERNET_PITCH.width / 2
    pos = np.array([rng.normal(0.0, 6.0), rng.uniform(40.0, 80.0), -rng.uniform(25.0, 45.0)])
    hfov = rng.uniform(60.0, 95.0)
    # aim so the far touch line sits in the upper part of the image: the bottom edge then reaches about the
    # near touch line (or, for narrow lenses and far cameras, one half is cut off at the side instead)
    target = np.array([rng.normal(0.0, 0.12 * hl), rng.uniform(-0.35 * hw, 0.25 * hw), 0.0])
    return camera_from_look_at(pos, target, _hfov_focal(hfov), rng.normal(0.0, 0.3))


def _with_distortion(camera: Camera, rng: np.random.Generator, cfg: CameraSamplerConfig) -> Camera:
    """Mild radial distortion: relative displacement at the image corner in [-max, +max/2] (barrel likelier)."""
    r2_corner = (camera.cx / camera.fx) ** 2 + (camera.cy / camera.fy) ** 2
    rel = rng.uniform(-cfg.distortion_max, cfg.distortion_max / 2)
    dist = np.zeros(12)
    dist[0] = rel / r2_corner
    return camera.with_distortion(dist)


def _draw(rng: np.random.Generator, cfg: CameraSamplerConfig) -> tuple[Camera, ViewKind]:
    u = rng.random()
    if u < cfg.high_wide_share:
        return _high_wide(rng), ViewKind.HIGH_WIDE
    # the same draw, rescaled to [0, 1), decides between broadcast and the other views (one draw as before)
    if (u - cfg.high_wide_share) / max(1.0 - cfg.high_wide_share, 1e-12) >= cfg.other_views_share:
        return _jittered_broadcast(rng, cfg), ViewKind.BROADCAST
    kind = (ViewKind.BEHIND_GOAL, ViewKind.TACTICAL, ViewKind.CLOSE_UP)[int(rng.integers(3))]
    if kind is ViewKind.BEHIND_GOAL:
        return _behind_goal(rng), kind
    if kind is ViewKind.TACTICAL:
        return _tactical(rng), kind
    return _jittered_broadcast(rng, cfg, zoom=float(rng.uniform(1.8, 4.0))), kind


def camera_acceptable(camera: Camera, image_wh: tuple[int, int], cfg: CameraSamplerConfig) -> bool:
    """Enough of the pitch in view (coverage of the image) and enough marking classes for the metric."""
    if camera.position[2] > -1.0:
        return False
    if pitch_coverage(camera, image_wh) < cfg.min_pitch_fraction:
        return False
    return len(project_polylines(camera, image_wh)) >= cfg.min_classes


def sample_camera(
    rng: np.random.Generator,
    image_wh: tuple[int, int] = REFERENCE_WH,
    cfg: CameraSamplerConfig | None = None,
) -> tuple[Camera, ViewKind]:
    """Draw one acceptable camera for ``image_wh`` (rejection sampling).

    Returns:
        ``(camera, kind)``; after ``max_tries`` rejections only broadcast poses are tried (the shipped real
        poses pass the default checks), and after as many more an unchecked one is returned with a warning.
    """
    cfg = cfg or CameraSamplerConfig()
    wh = (int(image_wh[0]), int(image_wh[1]))
    cam: Camera | None = None
    for _ in range(cfg.max_tries):
        cam, kind = _draw(rng, cfg)
        if cfg.distortion_prob > 0 and rng.random() < cfg.distortion_prob:
            cam = _with_distortion(cam, rng, cfg)
        cam = _to_size(cam, wh)
        if camera_acceptable(cam, wh, cfg):
            return cam, kind
    for _ in range(cfg.max_tries):  # pragma: no cover - the shipped poses are all acceptable
        cam = _to_size(_jittered_broadcast(rng, cfg), wh)
        if camera_acceptable(cam, wh, cfg):
            return cam, ViewKind.BROADCAST
    logger.warning(
        "no acceptable camera after %d tries; returning an unchecked broadcast pose", 2 * cfg.max_tries
    )
    return _to_size(_jittered_broadcast(rng, cfg), wh), ViewKind.BROADCAST
