"""Synthetic broadcast sequences with per-frame ground truth: shots from tripod cameras, cuts, moving players.

A broadcast shot is a PTZ head on a tripod: the camera centre is fixed while pan, tilt and zoom change smoothly
(sums of slow sinusoids, bounded rates). A clip is several shots separated by hard cuts; each shot has its own
camera position (the main camera, or with ``other_views`` a behind-goal / high tactical / close-up camera) and
its own scene (stadium, light, kits), and the players and the ball move continuously through it.

:func:`write_sequence` writes ``sequence.mp4`` (fast-start: its index first), ``cameras/camera_<frame>.json``
(the true camera of every frame, SoccerNet format), ``annotations/<frame>.json`` (the simulated annotator's
clicks, SoccerNet format) and ``sequence.json`` (fps, image size, shots, cut positions). Everything is a function
of the seed.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pitchcal._io import atomic_write
from pitchcal.camera import Camera
from pitchcal.synth.cameras import CameraSamplerConfig, ViewKind, camera_acceptable, sample_camera
from pitchcal.synth.render import render_camera
from pitchcal.synth.scene import Scene, SceneConfig, sample_scene

log = logging.getLogger(__name__)

__all__ = ["SequenceConfig", "SequenceShot", "sequence_cameras", "write_sequence"]

FloatArray = np.ndarray


@dataclass(frozen=True)
class SequenceConfig:
    """How a synthetic sequence is made.

    Attributes:
        image_wh: (W, H) of the video. fps: frame rate.
        shots: number of shots (cuts = shots - 1). shot_seconds: (min, max) shot length.
        other_views: share of shots from a non-broadcast camera (behind a goal, high tactical, close-up).
        pan_deg, tilt_deg: amplitudes of the pan / tilt motion (sum of two slow sinusoids each).
        zoom_log: amplitude of log-focal changes (0.3: focal within about x0.74..x1.35).
        period_s: (min, max) period of the motions.
        player_speed_mps: (min, max) running speed of the players.
        distortion_prob: share of shots whose lens has mild radial distortion (fixed over the shot).
        scene: scene content and effects (JPEG / noise per frame; blur and light per shot).
        supersample: marking anti-aliasing of the renderer.
        annotations: also write the simulated annotations (a little slower).
    """

    image_wh: tuple[int, int] = (960, 540)
    fps: float = 25.0
    shots: int = 4
    shot_seconds: tuple[float, float] = (3.0, 6.0)
    other_views: float = 0.25
    pan_deg: float = 12.0
    tilt_deg: float = 2.5
    zoom_log: float = 0.25
    period_s: tuple[float, float] = (4.0, 12.0)
    player_speed_mps: tuple[float, float] = (0.5, 6.0)
    distortion_prob: float = 0.3
    scene: SceneConfig = field(default_factory=lambda: SceneConfig(motion_blur_prob=0.0))
    supersample: int = 2
    annotations: bool = True


@dataclass
class SequenceShot:
    """One shot: frames ``start..stop-1``, its camera kind and its true cameras."""

    id: int
    start: int
    stop: int
    view: str
    cameras: list[Camera]
    scene: Scene

    def to_dict(self) -> dict[str, object]:
        c = self.cameras[0]
        return {
            "id": self.id,
            "start": self.start,
            "stop": self.stop,
            "view": self.view,
            "position_m": [round(float(v), 3) for v in c.position],
        }


def _motion(
    rng: np.random.Generator, amp: float, periods: tuple[float, float]
) -> Callable[[FloatArray], FloatArray]:
    """A smooth zero-start offset: sum of two sinusoids with random periods and phases, total amplitude ``amp``."""
    w = rng.uniform(0.3, 0.7)
    p1, p2 = rng.uniform(*periods, 2)
    f1, f2 = rng.uniform(0, 2 * math.pi, 2)
    a1, a2 = amp * w, amp * (1 - w)

    def f(t: FloatArray) -> FloatArray:
        return a1 * (np.sin(2 * math.pi * t / p1 + f1) - math.sin(f1)) + a2 * (
            np.sin(2 * math.pi * t / p2 + f2) - math.sin(f2)
        )

    return f


def _shot_cameras(
    rng: np.random.Generator, n: int, config: SequenceConfig, cams_cfg: CameraSamplerConfig
) -> tuple[list[Camera], str]:
    """True cameras of one shot: a fixed centre, smooth pan/tilt/zoom, every frame an acceptable view."""
    wh = config.image_wh
    t = np.arange(n) / config.fps
    for attempt in range(20):
        shrink = 0.8**attempt
        base, kind = sample_camera(rng, wh, cams_cfg)
        if rng.random() < config.other_views and kind is ViewKind.BROADCAST:
            base, kind = sample_camera(rng, wh, replace(cams_cfg, other_views_share=1.0))
        pan0, tilt0, roll0 = base.pan_tilt_roll
        dpan = _motion(rng, config.pan_deg * shrink, config.period_s)(t)
        dtilt = _motion(rng, config.tilt_deg * shrink, config.period_s)(t)
        dzoom = _motion(rng, config.zoom_log * shrink, config.period_s)(t)
        cams = [
            Camera.from_pan_tilt_roll(
                pan0 + dpan[i], tilt0 + dtilt[i], roll0, base.position, base.fx * math.exp(dzoom[i]), wh,
                fy=base.fy * math.exp(dzoom[i]), distortion=base.distortion,
            )
            for i in range(n)
        ]  # fmt: skip
        check = range(0, n, max(1, n // 12))
        if all(camera_acceptable(cams[i], wh, cams_cfg) for i in check):
            return cams, kind.value
    log.warning("no moving shot kept the pitch in view after 20 tries; using a static one")
    return [base] * n, kind.value


def sequence_cameras(seed: int, config: SequenceConfig = SequenceConfig()) -> list[SequenceShot]:  # noqa: B008
    """The shots (true cameras and scenes) of sequence ``seed``, without rendering anything."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 8]))
    cams_cfg = CameraSamplerConfig(
        other_views_share=0.0, high_wide_share=0.0, distortion_prob=config.distortion_prob
    )
    shots: list[SequenceShot] = []
    start = 0
    for s in range(config.shots):
        n = int(round(rng.uniform(*config.shot_seconds) * config.fps))
        n = max(n, 2)
        cams, view = _shot_cameras(rng, n, config, cams_cfg)
        scene = sample_scene(rng, cams[n // 2], config.scene)
        shots.append(SequenceShot(s, start, start + n, view, cams, scene))
        start += n
    return shots


def _moving_people(
    scene: Scene, rng: np.random.Generator, config: SequenceConfig
) -> Callable[[float], Scene]:
    """The scene at time t (s): every person runs along a smooth curved path; the ball drifts."""
    people = scene.people
    k = len(people)
    speed = rng.uniform(*config.player_speed_mps, k)
    heading = rng.uniform(0, 2 * math.pi, k)
    turn = rng.normal(0.0, 0.35, k)  # rad/s
    ball_v = rng.normal(0.0, 4.0, 2)

    def at(t: float) -> Scene:
        moved = []
        for i, p in enumerate(people):
            if abs(turn[i]) > 1e-6:
                dx = speed[i] / turn[i] * (math.sin(heading[i] + turn[i] * t) - math.sin(heading[i]))
                dy = -speed[i] / turn[i] * (math.cos(heading[i] + turn[i] * t) - math.cos(heading[i]))
            else:
                dx, dy = speed[i] * t * math.cos(heading[i]), speed[i] * t * math.sin(heading[i])
            moved.append(replace(p, xy=(p.xy[0] + dx, p.xy[1] + dy)))
        ball = scene.ball
        if ball is not None:
            ball = (ball[0] + ball_v[0] * t, ball[1] + ball_v[1] * t)
        return replace(scene, people=tuple(moved), ball=ball)

    return at


def write_sequence(
    out_dir: str | Path,
    seed: int,
    config: SequenceConfig = SequenceConfig(),  # noqa: B008
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, object]:
    """Render sequence ``seed`` into ``out_dir`` (see the module docstring for the files).

    Args:
        out_dir: output folder (created). seed: the sequence's seed. config: lengths, motions, effects.
        progress: called with (frames written, total) after every frame.

    Returns:
        The ``sequence.json`` content: ``{"seed", "fps", "image_wh", "frames", "cuts", "shots": [...]}``; a cut
        ``p`` means frame ``p`` starts a new shot.
    """
    from pitchcal.synth.annotator import simulate_annotation
    from pitchcal.synth.frames import occlusion_test
    from pitchcal.video import VideoWriter

    out = Path(out_dir)
    (out / "cameras").mkdir(parents=True, exist_ok=True)
    if config.annotations:
        (out / "annotations").mkdir(parents=True, exist_ok=True)
    shots = sequence_cameras(seed, config)
    total = shots[-1].stop
    wh = config.image_wh
    writer = VideoWriter(out / "sequence.mp4", config.fps, wh)  # fast-start: a copy cut short still decodes
    try:
        for shot in shots:
            srng = np.random.default_rng(np.random.SeedSequence([int(seed), 9, shot.id]))
            scene_at = _moving_people(shot.scene, srng, config)
            for i, cam in enumerate(shot.cameras):
                frame = shot.start + i
                frng = np.random.default_rng(np.random.SeedSequence([int(seed), 10, frame]))
                rendered = render_camera(
                    cam, scene_at(i / config.fps), frng, wh, supersample=config.supersample
                )
                writer.write(rendered.image)
                cam.to_json(out / "cameras" / f"camera_{frame:06d}.json")
                if config.annotations:
                    ann = simulate_annotation(cam, wh, frng, occluded=occlusion_test(rendered.occlusion, 1))
                    atomic_write(out / "annotations" / f"{frame:06d}.json", json.dumps(ann))
                if progress is not None:
                    progress(frame + 1, total)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    meta: dict[str, object] = {
        "seed": seed,
        "fps": config.fps,
        "image_wh": list(wh),
        "frames": total,
        "cuts": [s.start for s in shots[1:]],
        "shots": [s.to_dict() for s in shots],
    }
    atomic_write(out / "sequence.json", json.dumps(meta, indent=2))
    return meta


def read_sequence_truth(out_dir: str | Path) -> tuple[dict[str, object], list[Camera]]:
    """(``sequence.json`` content, the true camera of every frame) of a folder written by :func:`write_sequence`."""
    d = Path(out_dir)
    meta = json.loads((d / "sequence.json").read_text())
    n = int(meta["frames"])
    cams = [Camera.from_json(d / "cameras" / f"camera_{i:06d}.json") for i in range(n)]
    return meta, cams
