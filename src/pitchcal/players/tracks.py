"""Tracks in metres: each player's positions smoothed, speed and distance covered, gaps left as gaps.

Foot points projected frame by frame jitter by decimetres (the box's bottom edge moves by a pixel or two, and a
pixel is 5-20 cm on the far side of the pitch); differentiated at 25-50 fps that is metres per second of false
speed. A constant-velocity Kalman filter with a Rauch-Tung-Striebel smoother (both directions, no lag) removes
it: the player's acceleration is the process noise, the projection's jitter the measurement noise. It handles
missing frames by prediction, so short gaps (a missed detection) are bridged in the filter but get no rows;
gaps longer than ``max_gap_s`` split the track into segments that are smoothed apart, and no distance is
counted across them. One outlier pass drops detections far from the smoothed path (a box on the wrong player).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["TrackConfig", "Tracks", "smooth_tracks"]

FloatArray = np.ndarray


@dataclass(frozen=True)
class TrackConfig:
    """How tracks are smoothed.

    Attributes:
        fps: frames per second of the frame numbers. noise_m: jitter of the projected positions (std, metres).
        accel_mps2: the players' acceleration scale (process noise; larger follows turns faster, smooths less).
        max_gap_s: a gap longer than this splits a track into segments. outlier_sigma: residuals beyond this
            many standard deviations are dropped (one pass; 0: none).
    """

    fps: float = 25.0
    noise_m: float = 0.3
    accel_mps2: float = 3.0
    max_gap_s: float = 0.5
    outlier_sigma: float = 4.0


@dataclass
class Tracks:
    """Smoothed tracks, one row per input detection that had metres (sorted by id, then frame).

    Attributes:
        id, frame: (N,) track id (text) and frame. xy: (N, 2) smoothed metres. velocity: (N, 2) m/s.
        raw: (N, 2) the input metres. segment: (N,) segment number within the track. outlier: (N,) dropped by
        the outlier pass (its position is the smoothed one). summary: one dict per track (see :meth:`summaries`).
    """

    id: list[str]
    frame: np.ndarray
    xy: FloatArray
    velocity: FloatArray
    raw: FloatArray
    segment: np.ndarray
    outlier: np.ndarray
    fps: float
    summary: list[dict[str, Any]] = field(default_factory=list)

    @property
    def speed(self) -> FloatArray:
        return np.linalg.norm(self.velocity, axis=1)

    def to_csv(self) -> str:
        """The tracks as CSV: id, frame, time_s, x, y, vx, vy, speed, segment, raw_x, raw_y, outlier."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(
            ["id", "frame", "time_s", "x", "y", "vx", "vy", "speed", "segment", "raw_x", "raw_y", "outlier"]
        )
        sp = self.speed
        for i in range(len(self.id)):
            f = int(self.frame[i])
            w.writerow([self.id[i], f, f"{f / self.fps:.3f}", *(f"{v:.3f}" for v in self.xy[i]),
                        *(f"{v:.3f}" for v in self.velocity[i]), f"{sp[i]:.3f}", int(self.segment[i]),
                        *(f"{v:.3f}" for v in self.raw[i]), int(self.outlier[i])])  # fmt: skip
        return buf.getvalue()

    def summary_csv(self) -> str:
        buf = io.StringIO()
        if self.summary:
            w = csv.DictWriter(buf, fieldnames=list(self.summary[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(self.summary)
        return buf.getvalue()


def _rts(
    z: FloatArray, observed: np.ndarray, dt: float, q: float, r: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant-velocity Kalman filter + RTS smoother on a regular grid; x and y share one covariance.

    z: (T, 2) measurements (rows where ``observed`` is False are ignored). Returns (positions (T, 2),
    velocities (T, 2), position variances (T,))."""
    t_len = len(z)
    fm = np.array([[1.0, dt], [0.0, 1.0]])
    qm = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    first = int(np.argmax(observed))
    x = np.array([z[first], [0.0, 0.0]])  # (state 2, axes 2)
    p = np.diag([r, 144.0])  # unknown start speed, up to a sprint (12 m/s): a tighter prior biases it to 0
    xs_f, ps_f, xs_p, ps_p = (
        np.empty((t_len, 2, 2)),
        np.empty((t_len, 2, 2)),
        np.empty((t_len, 2, 2)),
        np.empty((t_len, 2, 2)),
    )
    for t in range(t_len):
        if t > 0:
            x, p = fm @ x, fm @ p @ fm.T + qm
        xs_p[t], ps_p[t] = x, p
        if observed[t]:
            s = p[0, 0] + r
            k = p[:, 0] / s
            x = x + np.outer(k, z[t] - x[0])
            p = p - np.outer(k, p[0])
        xs_f[t], ps_f[t] = x, p
    xs, ps = xs_f.copy(), ps_f.copy()
    for t in range(t_len - 2, -1, -1):
        c = ps_f[t] @ fm.T @ np.linalg.inv(ps_p[t + 1])
        xs[t] = xs_f[t] + c @ (xs[t + 1] - xs_p[t + 1])
        ps[t] = ps_f[t] + c @ (ps[t + 1] - ps_p[t + 1]) @ c.T
    return xs[:, 0], xs[:, 1], ps[:, 0, 0]


def _smooth_segment(
    frames: np.ndarray, z: FloatArray, cfg: TrackConfig
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """One segment (sorted unique frames, (n, 2) metres) -> (positions, velocities, outlier mask) at its frames."""
    t = frames - frames[0]
    grid = np.zeros((int(t[-1]) + 1, 2))
    grid[t] = z
    obs = np.zeros(len(grid), bool)
    obs[t] = True
    dt, q, r = 1.0 / cfg.fps, cfg.accel_mps2**2 * 1.0, cfg.noise_m**2
    pos, vel, var = _rts(grid, obs, dt, q, r)
    outlier = np.zeros(len(frames), bool)
    if cfg.outlier_sigma > 0 and len(frames) >= 5:
        res = np.linalg.norm(z - pos[t], axis=1)
        outlier = res > cfg.outlier_sigma * np.sqrt(r + var[t])
        if outlier.any() and not outlier.all():
            obs[t[outlier]] = False
            pos, vel, var = _rts(grid, obs, dt, q, r)
    return pos[t], vel[t], outlier


def _summary(
    tid: str, frames: np.ndarray, xy: FloatArray, vel: FloatArray, seg: np.ndarray, fps: float
) -> dict[str, Any]:
    dist, secs = 0.0, 0.0
    for s in np.unique(seg):
        m = seg == s
        dist += float(np.linalg.norm(np.diff(xy[m], axis=0), axis=1).sum())
        secs += float(frames[m][-1] - frames[m][0]) / fps
    sp = np.linalg.norm(vel, axis=1)
    return {
        "id": tid, "frames": len(frames), "segments": int(len(np.unique(seg))), "first_frame": int(frames[0]),
        "last_frame": int(frames[-1]), "seconds": round(secs, 2), "distance_m": round(dist, 2),
        "mean_speed_mps": round(dist / secs, 3) if secs > 0 else math.nan,
        "max_speed_mps": round(float(sp.max()), 3) if len(sp) else math.nan,
    }  # fmt: skip


def smooth_tracks(
    ids: list[str], frames: np.ndarray, xy: FloatArray, config: TrackConfig = TrackConfig()
) -> Tracks:  # noqa: B008
    """Smooth every track (rows with the same id) in metres.

    Args:
        ids: (N,) track ids. frames: (N,) frame numbers. xy: (N, 2) pitch metres; rows with NaN are left out.
            Several rows of one id in one frame are averaged. config: frame rate and filter settings.
    """
    frames = np.asarray(frames, dtype=np.int64)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    keep = np.all(np.isfinite(xy), axis=1)
    by_id: dict[str, list[int]] = {}
    for i in np.flatnonzero(keep):
        by_id.setdefault(str(ids[i]), []).append(int(i))
    max_gap = max(1, int(round(config.max_gap_s * config.fps)))
    cols: dict[str, list[Any]] = {k: [] for k in ("id", "frame", "xy", "vel", "raw", "seg", "out")}
    summaries = []
    for tid in sorted(by_id, key=lambda s: (len(s), s)):
        idx = np.array(by_id[tid])
        uf, inv = np.unique(frames[idx], return_inverse=True)
        raw = np.zeros((len(uf), 2))
        np.add.at(raw, inv, xy[idx])
        raw /= np.bincount(inv, minlength=len(uf))[:, None]
        seg = np.concatenate([[0], np.cumsum(np.diff(uf) > max_gap)])
        pos, vel, out = np.empty_like(raw), np.empty_like(raw), np.zeros(len(uf), bool)
        for s in np.unique(seg):
            m = seg == s
            pos[m], vel[m], out[m] = _smooth_segment(uf[m], raw[m], config)
        cols["id"] += [tid] * len(uf)
        for k, v in (("frame", uf), ("xy", pos), ("vel", vel), ("raw", raw), ("seg", seg), ("out", out)):
            cols[k].append(v)
        summaries.append(_summary(tid, uf, pos, vel, seg, config.fps))
    cat = {
        k: np.concatenate(v) if v else np.zeros((0, 2) if k in ("xy", "vel", "raw") else 0)
        for k, v in cols.items()
        if k != "id"
    }
    return Tracks(cols["id"], cat["frame"].astype(np.int64), cat["xy"], cat["vel"], cat["raw"], cat["seg"].astype(np.int64),
                  cat["out"].astype(bool), config.fps, summaries)  # fmt: skip
