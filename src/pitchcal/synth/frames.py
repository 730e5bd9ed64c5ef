"""Synthetic frames with exact ground truth: the public entry points ``render_frame`` and ``iter_frames``.

Everything is a function of ``(seed, index)``: the camera, the scene, the per-frame noise and the simulated
annotation each draw from their own child of ``SeedSequence([seed, index])``, so frame ``i`` is the same whether
it is rendered alone, in a loop or by any worker, and changing one part (e.g. the annotation) does not change
the others.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from pitchcal.camera import Camera
from pitchcal.synth.annotator import simulate_annotation, true_keypoints, true_lines
from pitchcal.synth.cameras import CameraSamplerConfig, ViewKind, sample_camera
from pitchcal.synth.render import render_camera
from pitchcal.synth.scene import SceneConfig, sample_scene

__all__ = ["SynthConfig", "SynthFrame", "frame_rngs", "iter_frames", "occlusion_test", "render_frame"]


@dataclass(frozen=True)
class SynthConfig:
    """How synthetic frames are made.

    Attributes:
        image_wh: (W, H) of the frames; cameras are sampled at 960 x 540 and rescaled.
        cameras: the camera sampler (share of other views, distortion, view checks).
        scene: scene content and image effects (players, shadows, blur, noise, JPEG...).
        supersample: anti-aliasing factor of the markings.
        annotation_noise_px: click noise of the simulated annotation (0: exact points on the metric's polylines).
        occlusion_margin_px: annotation points within this distance of an occluder count as hidden.
    """

    image_wh: tuple[int, int] = (960, 540)
    cameras: CameraSamplerConfig = field(default_factory=CameraSamplerConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    supersample: int = 4
    annotation_noise_px: float = 0.0
    occlusion_margin_px: int = 1


@dataclass
class SynthFrame:
    """One synthetic frame and its ground truth.

    Attributes:
        image: (H, W, 3) uint8 BGR (OpenCV order).
        annotation: SoccerNet normalised annotation (what ``<id>.json`` holds).
        camera: the ground-truth camera (pixels of ``image``).
        keypoints: (57, 2) float64 exact keypoints in pixels, NaN when not in the image (+- 3 px margin).
        lines: (23, 2, 2) float64 exact visible segment extremities in pixels, NaN when not visible.
        seed, index: what the frame was made from. view: the camera kind (``ViewKind`` value).
        occlusion: (H, W) bool, True where players, the ball or an overlay hide the pitch.
    """

    image: np.ndarray
    annotation: dict
    camera: Camera
    keypoints: np.ndarray
    lines: np.ndarray
    seed: int = 0
    index: int = 0
    view: str = ViewKind.BROADCAST.value
    occlusion: np.ndarray | None = None


def frame_rngs(seed: int, index: int) -> tuple[np.random.Generator, ...]:
    """Independent random streams (camera, scene, render, annotation) of frame ``index`` of ``seed``."""
    if seed < 0 or index < 0:
        raise ValueError(f"seed and index must be non-negative, got {seed}, {index}")
    children = np.random.SeedSequence([int(seed), int(index)]).spawn(4)
    return tuple(np.random.default_rng(c) for c in children)


def occlusion_test(mask: np.ndarray, margin_px: int = 1):  # type: ignore[no-untyped-def]
    """An ``occluded(uv (N, 2)) -> (N,) bool`` callback from an (H, W) bool mask (dilated by ``margin_px``)."""
    import cv2

    m: np.ndarray = mask.astype(np.uint8)
    if margin_px > 0 and m.any():
        k = 2 * margin_px + 1
        m = cv2.dilate(m, np.ones((k, k), np.uint8))
    h, w = m.shape

    def occluded(uv: np.ndarray) -> np.ndarray:
        p = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(p), dtype=bool)
        ok = np.all(np.isfinite(p), axis=1)
        xi = np.clip(np.round(p[ok, 0]).astype(int), 0, w - 1)
        yi = np.clip(np.round(p[ok, 1]).astype(int), 0, h - 1)
        out[ok] = m[yi, xi] > 0
        return out

    return occluded


def render_frame(seed: int, index: int, config: SynthConfig = SynthConfig()) -> SynthFrame:  # noqa: B008
    """Render frame ``index`` of the synthetic set ``seed`` (reproducible: same arguments, same bytes)."""
    cam_rng, scene_rng, render_rng, ann_rng = frame_rngs(seed, index)
    wh = (int(config.image_wh[0]), int(config.image_wh[1]))
    camera, view = sample_camera(cam_rng, wh, config.cameras)
    scene = sample_scene(scene_rng, camera, config.scene)
    rendered = render_camera(camera, scene, render_rng, wh, supersample=config.supersample)
    annotation = simulate_annotation(
        camera,
        wh,
        ann_rng,
        noise_px=config.annotation_noise_px,
        occluded=occlusion_test(rendered.occlusion, config.occlusion_margin_px),
    )
    return SynthFrame(
        image=rendered.image,
        annotation=annotation,
        camera=camera,
        keypoints=true_keypoints(camera, wh),
        lines=true_lines(camera, wh),
        seed=seed,
        index=index,
        view=view.value,
        occlusion=rendered.occlusion,
    )


def iter_frames(seed: int, start: int = 0, config: SynthConfig = SynthConfig()) -> Iterator[SynthFrame]:  # noqa: B008
    """Frames ``start, start + 1, ...`` of set ``seed``, endlessly (training draws from it on the fly)."""
    index = start
    while True:
        yield render_frame(seed, index, config)
        index += 1
