"""A camera's projected ground markings sampled inside the image, matched to marking pixels, and its alignment.

Every projected ground marking (lines, circles, arcs) is sampled every few pixels inside the image; each sample
searches along its normal for the nearest marking pixel of the same direction (:func:`match_markings`), and
:func:`alignment` tells the share of samples that sit on a marking and of marking pixels a projected marking
explains."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.evidence.config import ImageRefineConfig
from pitchcal.evidence.markings import MarkingEvidence
from pitchcal.pitch import SOCCERNET_PITCH, Marking

__all__ = [
    "GROUND_MARKINGS",
    "Alignment",
    "Samples",
    "alignment",
    "match_markings",
    "projected_samples",
]


GROUND_MARKINGS: tuple[Marking, ...] = tuple(m for m in Marking if not m.is_goal)


@dataclass(frozen=True)
class Alignment:
    """How well a camera's projected ground markings sit on marking pixels.

    Attributes:
        samples: projected samples inside the image.
        on_marking: share of them with a marking pixel of the same direction within ``align_px``.
        explained: share of the frame's marking pixels within ``align_px`` of a projected marking.
    """

    samples: int
    on_marking: float
    explained: float

    def to_dict(self) -> dict[str, float | None]:
        explained = None if np.isnan(self.explained) else round(self.explained, 4)
        return {"samples": self.samples, "on_marking": round(self.on_marking, 4), "explained": explained}


@lru_cache(maxsize=1)
def _world_polylines(step_m: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Dense world polylines of the ground markings, concatenated: ((P, 3) points, (P,) marking index)."""
    polys = [(k, p) for k, (m, p) in enumerate(
        (m, p) for m, p in SOCCERNET_PITCH.dense_polylines(step_m).items() if m in GROUND_MARKINGS
    )]  # fmt: skip
    pts = np.concatenate([p for _, p in polys])
    idx = np.concatenate([np.full(len(p), k) for k, p in polys])
    pts.setflags(write=False)
    idx.setflags(write=False)
    return pts, idx


@dataclass(frozen=True)
class Samples:
    """Projected marking samples of one camera: world points, pixels and unit tangents."""

    world: np.ndarray  # (N, 3)
    pixels: np.ndarray  # (N, 2)
    tangents: np.ndarray  # (N, 2)

    def __len__(self) -> int:
        return len(self.pixels)

    def take(self, index: np.ndarray) -> Samples:
        """The samples at ``index`` (a bool mask or integer positions)."""
        return Samples(self.world[index], self.pixels[index], self.tangents[index])


def projected_samples(camera: Camera, image_wh: tuple[int, int], step_px: float) -> Samples:
    """The camera's in-image ground markings sampled every ``step_px`` px along each projected marking, with
    the world point each sample comes from (behind-the-camera and outside points are left out)."""
    w, h = image_wh
    world, mark = _world_polylines()
    uv = camera.pitch_to_image(world)
    ok = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0)
    ok &= uv[:, 1] <= h - 1
    # runs of consecutive visible samples of one marking
    brk = np.concatenate([[True], mark[1:] != mark[:-1]])
    start = ok & (brk | ~np.concatenate([[False], ok[:-1]]))
    run_id = np.cumsum(start) - 1
    sel = np.flatnonzero(ok)
    if len(sel) < 2:
        return Samples(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 2)))
    rid = run_id[sel]
    p = uv[sel]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    same = rid[1:] == rid[:-1]
    step = np.where(same, step, 0.0)
    cum = np.concatenate([[0.0], np.cumsum(step)])
    # tangents: central differences inside a run, one-sided at its ends
    nxt = np.concatenate([p[1:], p[-1:]])
    prv = np.concatenate([p[:1], p[:-1]])
    has_next = np.concatenate([same, [False]])
    has_prev = np.concatenate([[False], same])
    tan = np.where(has_next[:, None], nxt, p) - np.where(has_prev[:, None], prv, p)
    norm = np.linalg.norm(tan, axis=1)
    # thin to one sample per step_px of arc length (per run)
    bucket = np.floor(cum / step_px).astype(np.int64)
    first = np.concatenate([[True], (bucket[1:] != bucket[:-1]) | ~same])
    keep = first & (norm > 1e-9)
    t = tan[keep] / norm[keep, None]
    return Samples(world[sel][keep], p[keep], t)


@dataclass(frozen=True)
class _SearchTable:
    """The marking response along each sample's normal at whole-pixel offsets ``-window..window``: one table
    serves every smaller window (the same candidate pixels), so the start camera's alignment and its first
    matching round sample the image once."""

    pixels: np.ndarray  # (N, 2) the samples
    normal: np.ndarray  # (N, 2) their unit normals
    offsets: np.ndarray  # (T,) px along the normal
    strength: np.ndarray  # (N, T) float32 response
    ok: np.ndarray  # (N, T) bool: a response whose marking continues along the sample's tangent


def _search_table(ev: MarkingEvidence, smp: Samples, window: float, reach_px: float) -> _SearchTable:
    """Sample the response along each sample's normal within ``window``; a candidate counts only where its
    marking also continues ``reach_px`` along the sample's tangent on both sides (a marking of the same
    direction; a player's limb or a crossing line does not)."""
    pts, tan = smp.pixels, smp.tangents
    normal = np.column_stack([-tan[:, 1], tan[:, 0]])
    offsets = np.arange(-window, window + 0.5, 1.0)
    cand = pts[:, None, :] + offsets[None, :, None] * normal[:, None, :]  # (N, T, 2)

    def sample(xy: np.ndarray) -> np.ndarray:
        return cv2.remap(
            ev.strength, xy[..., 0].astype(np.float32), xy[..., 1].astype(np.float32), cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT, borderValue=0,
        )  # fmt: skip

    strength = sample(cand).astype(np.float32)
    # the marking must continue along the tangent: checked only where there is a response (most offsets have none)
    ok = strength > 0
    hit = np.nonzero(ok)
    if len(hit[0]):
        at, along = cand[hit][:, None, :], reach_px * tan[hit[0]][:, None, :]
        ok[hit] = ((sample(at + along) > 0) & (sample(at - along) > 0)).ravel()
    return _SearchTable(pts, normal, offsets, strength, ok)


def _within(table: _SearchTable, window: float) -> _SearchTable:
    """The table cut to a smaller ``window`` (the offsets :func:`_search_table` would sample for it)."""
    want = np.arange(-window, window + 0.5, 1.0)
    if len(want) == len(table.offsets):
        return table
    first = int(np.searchsorted(table.offsets, want[0]))
    cols = slice(first, first + len(want))
    if first + len(want) > len(table.offsets) or not np.array_equal(table.offsets[cols], want):
        raise ValueError(f"window {window} is not within the table's offsets")
    return _SearchTable(table.pixels, table.normal, want, table.strength[:, cols], table.ok[:, cols])


def _pick(table: _SearchTable, window: float) -> tuple[np.ndarray, np.ndarray]:
    """For each sample the matched marking pixel along its normal within ``window``: the strongest valid response
    (weighted towards the sample), at the centre of its ridge -> ((N, 2) matched pixels, (N,) bool found)."""
    t = _within(table, window)
    offsets, strength = t.offsets, t.strength
    score = np.where(t.ok, strength * np.exp(-0.5 * (offsets[None, :] / max(window / 2, 1.0)) ** 2), 0.0)
    best = np.argmax(score, axis=1)
    rows = np.arange(len(t.pixels))
    found = score[rows, best] > 0
    # sub-pixel: the response-weighted centroid of the ridge around the best offset (a thick, near marking is a
    # plateau several pixels wide; its centre is the marking's centre line)
    k = np.arange(-3, 4)
    cols = np.clip(best[:, None] + k[None, :], 0, len(offsets) - 1)
    valid = (best[:, None] + k[None, :] >= 0) & (best[:, None] + k[None, :] < len(offsets))
    wts = np.where(valid, strength[rows[:, None], cols], 0.0)
    total = wts.sum(axis=1)
    shift = np.where(total > 0, (wts * offsets[cols]).sum(axis=1) / np.maximum(total, 1e-6), offsets[best])
    return t.pixels + shift[:, None] * t.normal, found


def _shares_table(a: float, b: float) -> bool:
    """Whether one search table serves both windows (whole-pixel windows: the smaller's offsets are the larger's)."""
    return float(a).is_integer() and float(b).is_integer()


def _start_table(ev: MarkingEvidence, samples: Samples, config: ImageRefineConfig) -> tuple[_SearchTable, bool]:
    """The start camera's search table, and whether its first matching round reads it too (one table of the image
    for the alignment and that round, when :func:`_shares_table` allows)."""
    first = config.windows_px[0] if config.windows_px else config.align_window_px
    shared = _shares_table(first, config.align_window_px)
    window = max(first, config.align_window_px) if shared else config.align_window_px
    return _search_table(ev, samples, window, config.reach_px), shared


def match_markings(
    camera: Camera,
    ev: MarkingEvidence,
    window: float,
    config: ImageRefineConfig = ImageRefineConfig(),
    samples: Samples | None = None,
) -> tuple[Samples, np.ndarray]:
    """The camera's projected samples matched to marking pixels -> (the matched samples, (N, 2) their pixels)."""
    h, w = ev.strength.shape
    smp = projected_samples(camera, (w, h), config.sample_px) if samples is None else samples
    if len(smp) == 0:
        return smp, np.zeros((0, 2))
    return _matched(smp, _search_table(ev, smp, window, config.reach_px), window)


def _matched(smp: Samples, table: _SearchTable, window: float) -> tuple[Samples, np.ndarray]:
    matched, found = _pick(table, window)
    return smp.take(found), matched[found]


def alignment(
    camera: Camera,
    ev: MarkingEvidence,
    config: ImageRefineConfig = ImageRefineConfig(),
    explained: bool = True,
    samples: Samples | None = None,
) -> Alignment:
    """The :class:`Alignment` of a camera with the evidence (``explained`` NaN when not asked for: it costs a
    full-image dilation); ``samples``: the camera's :func:`projected_samples`, when already made."""
    h, w = ev.strength.shape
    smp = projected_samples(camera, (w, h), config.sample_px) if samples is None else samples
    if len(smp) == 0:
        return Alignment(0, 0.0, 0.0)
    return _aligned(smp, ev, config, explained, _search_table(ev, smp, config.align_window_px, config.reach_px))


def _aligned(
    smp: Samples, ev: MarkingEvidence, config: ImageRefineConfig, explained: bool, table: _SearchTable
) -> Alignment:
    matched, found = _pick(table, config.align_window_px)
    dist = np.linalg.norm(matched - smp.pixels, axis=1)
    on = found & (dist <= config.align_px)
    return Alignment(len(smp), float(on.mean()), _explained(smp, ev, config) if explained else float("nan"))


def _explained(smp: Samples, ev: MarkingEvidence, config: ImageRefineConfig) -> float:
    """Share of the frame's marking pixels within reach of a projected marking sample."""
    total = ev.count
    if not total:
        return 0.0
    h, w = ev.strength.shape
    drawn = np.zeros((h, w), dtype=np.uint8)
    xy = np.clip(np.rint(smp.pixels).astype(int), 0, [w - 1, h - 1])
    drawn[xy[:, 1], xy[:, 0]] = 255
    near = cv2.dilate(drawn, _reach_kernel(int(2 * (config.align_px + config.sample_px / 2) + 1)))
    return cv2.countNonZero(cv2.bitwise_and(near, ev.strength)) / total


@lru_cache(maxsize=4)
def _reach_kernel(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
