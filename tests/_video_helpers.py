"""Helpers of the video tests: known camera sequences, a per-frame solver with noise, simple rendered frames."""

from __future__ import annotations

import struct
from pathlib import Path

import av
import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from pitchcal.camera import Camera
from pitchcal.draw import draw_pitch_overlay
from pitchcal.pitch import SOCCERNET_PITCH
from pitchcal.video import FrameCalibration

WH = (960, 540)
# two tripod positions: the main camera and one on the far side
SHOTS = ((0.0, 50.0, -14.0, 8.0), (20.0, -45.0, -12.0, 188.0))


def gt_sequence(n_per_shot: int = 50, shots=SHOTS, seed: int = 0) -> tuple[list[Camera], list[int]]:
    """Fixed centre per shot, smooth pan/tilt/zoom (25 fps): (cameras, shot id per frame)."""
    rng = np.random.default_rng(seed)
    cams, sid = [], []
    for s, (x, y, z, pan0) in enumerate(shots):
        ph = rng.uniform(0, 2 * np.pi)
        for t in range(n_per_shot):
            tt = t / 25
            pan = pan0 + 15 * np.sin(0.5 * tt + ph)
            tilt = 75 + 2 * np.sin(0.7 * tt)
            f = 1400 * np.exp(0.2 * np.sin(0.3 * tt + ph))
            cams.append(Camera.from_pan_tilt_roll(pan, tilt, 0.0, [x, y, z], f))
            sid.append(s)
    return cams, sid


def visible_keypoints(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    world = SOCCERNET_PITCH.keypoints
    uv, front = cam.project(world)
    vis = front & (uv[:, 0] >= 0) & (uv[:, 0] < WH[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < WH[1])
    return uv, vis


def fit_frame(obs: np.ndarray, world: np.ndarray, init: Camera) -> Camera:
    """A free single-frame fit (rotation, centre, focal) to noisy keypoints: the jitter of per-frame calibration."""
    x0 = np.concatenate([Rotation.from_matrix(init.rotation).as_rotvec(), init.position, [np.log(init.fx)]])

    def cam_of(x: np.ndarray) -> Camera:
        f = np.exp(x[6])
        return Camera(f, f, WH[0] / 2, WH[1] / 2, Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6])

    def fun(x: np.ndarray) -> np.ndarray:
        uv, _ = cam_of(x).project(world)
        return (uv - obs).ravel()

    return cam_of(least_squares(fun, x0, method="lm").x)


def per_frame_results(
    cams: list[Camera], seed: int = 1, noise_px: float = 1.5, miss: float = 0.1, wrong: float = 0.0
) -> list[FrameCalibration]:
    """What a single-frame calibrator gives: noisy keypoints, a free fit, some frames missed, some wrong."""
    rng = np.random.default_rng(seed)
    world = SOCCERNET_PITCH.keypoints
    out = []
    for i, c in enumerate(cams):
        uv, vis = visible_keypoints(c)
        if vis.sum() < 6 or rng.random() < miss:
            out.append(FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS"))
            continue
        obs = uv[vis] + rng.normal(0, noise_px, (int(vis.sum()), 2))
        init = Camera(c.fx * 1.05, c.fy * 1.05, c.cx, c.cy, c.rotation, c.position + rng.normal(0, 2, 3))
        est = fit_frame(obs, world[vis], init)
        if rng.random() < wrong:  # a badly wrong camera (e.g. a mirrored or misassigned solution)
            r = Rotation.from_rotvec([0.0, 0.0, 0.15]).as_matrix() @ est.rotation
            est = Camera(est.fx * 1.3, est.fy * 1.3, est.cx, est.cy, r, est.position)
        kp = np.full((57, 3), np.nan)
        kp[vis, :2] = obs
        kp[vis, 2] = 0.9
        out.append(FrameCalibration(i, est, 0.8, kp))
    return out


def render(cam: Camera | None, grass=(40, 120, 40), seed: int = 0) -> np.ndarray:
    """A simple frame: grass with a little texture and the pitch lines in white (no pitch when cam is None)."""
    rng = np.random.default_rng(seed)
    if cam is None:
        img = np.empty((WH[1], WH[0], 3), np.uint8)
        img[:] = (200, 170, 120)  # a crowd / sky-like frame
        img[:270] = (235, 206, 135)
    else:
        img = np.empty((WH[1], WH[0], 3), np.uint8)
        img[:] = grass
    noise = rng.integers(-6, 7, img.shape, dtype=np.int16)
    img = np.clip(img.astype(np.int16) + noise, 0, 255).astype(np.uint8)
    if cam is not None:
        img = draw_pitch_overlay(img, cam, color=(235, 235, 235), goal_color=(250, 250, 250), thickness=2)
    return img


BITS = 12


def stamp(img: np.ndarray, index: int) -> np.ndarray:
    """Write the frame index as a 12-bit barcode of 24 px squares in the bottom-left corner."""
    for b in range(BITS):
        v = 255 if (index >> b) & 1 else 0
        img[WH[1] - 28 : WH[1] - 4, 4 + 28 * b : 28 + 28 * b] = v
    return img


def read_stamp(img: np.ndarray) -> int:
    idx = 0
    for b in range(BITS):
        block = img[WH[1] - 24 : WH[1] - 8, 8 + 28 * b : 24 + 28 * b]
        if block.mean() > 127:
            idx |= 1 << b
    return idx


def write_video(
    path: Path, cams: list[Camera | None], grass_by_frame=None, fps: float = 25.0, faststart: bool = False
) -> Path:
    """The stamped frames as an mp4: OpenCV's ``mp4v`` (index at the end, as many tools write them), or with
    ``faststart`` pitchcal's :class:`~pitchcal.video.VideoWriter` (H.264, index first)."""
    from pitchcal.video import VideoWriter

    if faststart:
        w = VideoWriter(path, fps, WH)
    else:
        w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, WH)
        assert w.isOpened()
    for i, c in enumerate(cams):
        g = grass_by_frame[i] if grass_by_frame is not None else (40, 120, 40)
        w.write(stamp(render(c, g, seed=i), i))
    if faststart:
        w.close()
    else:
        w.release()
    return path


def write_av_video(path: Path, cams: list[Camera | None], fps: int = 25, audio: bool = True) -> Path:
    """Stamped frames as a fast-start H.264 mp4 with interleaved AAC sound (PyAV), like broadcast clips: a cut
    can fall in the sound between two frames' data."""
    c = av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"})
    v = c.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=fps)
    v.width, v.height, v.pix_fmt = WH[0], WH[1], "yuv420p"
    a = c.add_stream("aac", rate=48000) if audio else None
    sent = 0
    for i, cam in enumerate(cams):
        img = stamp(render(cam, seed=i), i)
        c.mux(v.encode(av.VideoFrame.from_ndarray(img, format="bgr24")))
        while a is not None and sent < (i + 1) * 48000 // fps:
            f = av.AudioFrame.from_ndarray(np.zeros((1, 1024), np.float32), format="fltp", layout="mono")
            f.sample_rate, f.pts = 48000, sent
            sent += 1024
            c.mux(a.encode(f))
    c.mux(v.encode(None))
    if a is not None:
        c.mux(a.encode(None))
    c.close()
    return path


def overstate_frame_count(path: Path, extra: int) -> None:
    """Make the header of a complete mp4 announce ``extra`` more frames than it holds: its first ``stts`` (the
    video track's sample durations) lists more samples than the sample table has (OpenCV, FFmpeg's ``nb_frames``
    then count them)."""
    b = bytearray(path.read_bytes())
    i = b.find(b"stts") - 4
    n = struct.unpack_from(">I", b, i + 12)[0]
    last = i + 16 + 8 * (n - 1)
    struct.pack_into(">I", b, last, struct.unpack_from(">I", b, last)[0] + extra)
    path.write_bytes(bytes(b))


def is_faststart(path: Path) -> bool:
    """The mp4's index (moov) comes before its media data (mdat)."""
    from pitchcal.video.io import _top_level_boxes

    kinds = [k for k, _ in _top_level_boxes(path)]
    return b"moov" in kinds and b"mdat" in kinds and kinds.index(b"moov") < kinds.index(b"mdat")


class OracleDetector:
    """A detector for videos written by :func:`write_video`: reads the frame's stamp, answers its prepared result."""

    def __init__(self, results: list[FrameCalibration], fail_after: int | None = None) -> None:
        self.results = results
        self.seen: list[int] = []
        self.fail_after = fail_after

    def __call__(self, frames: list[np.ndarray]) -> list[FrameCalibration]:
        if self.fail_after is not None and len(self.seen) >= self.fail_after:
            raise KeyboardInterrupt  # simulates an interruption of the run
        out = []
        for img in frames:
            i = read_stamp(img)
            self.seen.append(i)
            out.append(self.results[i])
        return out
