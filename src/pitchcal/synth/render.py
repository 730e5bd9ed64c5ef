"""Vectorised renderer of broadcast-like frames for a known camera (numpy + OpenCV, no torch).

Per pixel, the viewing ray of the full camera model (distortion included: the normalised coordinates of a coarse
pixel grid are undistorted exactly and interpolated) meets the ground plane; grass colour, mowing stripes, texture
and shadows are functions of that ground point, so they are fixed to the pitch, not to the image. Rays that miss
the floor (pitch plus surround up to the advertising boards) hit, nearest first, the boards, the stand front, the
stands (a crowd texture on a slope) or a facade, else the sky. Markings are 12 cm wide polygons of the pitch model
projected with the camera (dense pieces, so distortion bends them) and filled on a supersampled mask, which gives
exact anti-aliased coverage; paint wear comes from a texture in ground coordinates. Goals (12 cm cylinders and a
net), players and referees (upright, perspective-correct figures standing on their ground point, with cast
shadows), the ball and a score overlay are drawn far to near. Then colour grading, vignette, blur, motion blur,
sensor noise and JPEG artefacts.

The layers live in their own modules: :mod:`pitchcal.synth.raster` (rays, texture lookups, projection),
:mod:`pitchcal.synth.ground` (grass and markings), :mod:`pitchcal.synth.background` (boards, stands, sky),
:mod:`pitchcal.synth.goals` and :mod:`pitchcal.synth.figures` (goals, people, ball, shadows) and
:mod:`pitchcal.synth.effects` (flares, overlay, camera effects); this module composites them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH, Pitch
from pitchcal.synth.background import background_image
from pitchcal.synth.effects import camera_effects, draw_flares, draw_overlay
from pitchcal.synth.figures import draw_objects, figures_world, shadow_mask
from pitchcal.synth.ground import ground_luminance, marking_coverage, paint_markings, shadow_factor
from pitchcal.synth.raster import world_rays
from pitchcal.synth.scene import Scene

__all__ = ["Rendered", "render_camera"]


@dataclass
class Rendered:
    """A rendered frame.

    Attributes:
        image: (H, W, 3) uint8 BGR.
        occlusion: (H, W) bool, True where a player, referee, the ball or a screen overlay hides the pitch.
    """

    image: np.ndarray
    occlusion: np.ndarray


def render_camera(
    camera: Camera,
    scene: Scene,
    rng: np.random.Generator,
    image_wh: tuple[int, int] | None = None,
    supersample: int = 4,
    pitch: Pitch = SOCCERNET_PITCH,
) -> Rendered:
    """Render ``scene`` through ``camera``.

    Args:
        camera: the camera, in pixels of ``image_wh``.
        scene: stadium, people, light and effects (see :func:`pitchcal.synth.scene.sample_scene`).
        rng: random stream for per-frame noise (sensor-noise offsets).
        image_wh: (W, H); default the size implied by the principal point.
        supersample: marking coverage is rasterised at this factor and area-averaged (anti-aliasing).

    Returns:
        :class:`Rendered` with the (H, W, 3) uint8 BGR image and the (H, W) bool occlusion mask.
    """
    w, h = image_wh if image_wh is not None else camera.image_wh
    if w < 8 or h < 8:
        raise ValueError(f"image_wh must be at least 8 x 8, got {(w, h)}")
    dx, dy, dz = world_rays(camera, w, h)
    x0, y0, z0 = (float(v) for v in camera.position)
    hl, hw = pitch.length / 2, pitch.width / 2
    bx, by = hl + scene.board_gap_ends_m, hw + scene.board_gap_sides_m
    down = dz > 1e-6
    t = np.float32(-z0) / np.maximum(dz, np.float32(1e-6))
    gx = x0 + t * dx
    gy = y0 + t * dy
    np.clip(gx, -600, 600, out=gx)  # beyond the floor only; keeps texture coordinates in remap's int16 range
    np.clip(gy, -600, 600, out=gy)
    floor = down & (np.abs(gx) < bx) & (np.abs(gy) < by)

    # ---- grass: stripes, texture, patchiness and a stand's shadow, in ground coordinates
    lum = ground_luminance(scene, gx, gy, t, camera.fx, pitch)
    # cast shadows of the figures, goal frames and ball (one mask for all lights)
    figures = figures_world(camera, scene)
    shadow = shadow_mask(camera, scene, pitch, figures, w, h)
    sidx = np.flatnonzero(shadow)
    if sidx.size:
        lum_flat = lum.reshape(-1)
        lum_flat[sidx] *= shadow_factor(scene, shadow.ravel()[sidx])
    img = lum[..., None] * np.asarray(scene.grass_bgr, np.float32)[None, None, :]

    # ---- markings: supersampled coverage of the projected 12 cm polygons, worn by a ground texture
    cov = marking_coverage(camera, scene, pitch, w, h, max(1, int(supersample)))
    paint_markings(img, cov, floor, (gx, gy), shadow, scene)

    # ---- rays missing the floor: boards, stands, facade, sky (at half resolution, upsampled)
    if not floor.all():
        bgimg = background_image(scene, camera, w, h, bx, by, pitch)
        cv2.copyTo(bgimg, (~floor).astype(np.uint8), img)
    out = cv2.convertScaleAbs(img)  # saturating, rounding float -> uint8 (values are >= 0)

    # ---- goals, people, ball (far to near), screen overlay, then the camera's image effects
    occ = np.zeros((h, w), np.uint8)
    draw_objects(out, occ, camera, scene, pitch, figures)
    if scene.floodlights:
        draw_flares(out, camera, scene)
    if scene.overlay is not None:
        draw_overlay(out, occ, scene.overlay)
    out = camera_effects(out, scene, rng)
    return Rendered(image=out, occlusion=occ.astype(bool))
