"""The image as the final judge: marking pixels, a camera's alignment with them, and refinement against them.

Pitch markings are white, thin and on grass in every broadcast, whatever the renderer or the broadcaster, so
their pixels need no trained model: :func:`marking_evidence` is a white top-hat of the darkest channel
(``min(R, G, B)``: bright only where every channel is, so green grass and coloured kits stay dark) with a threshold
taken from the frame's own response statistics, and a structure-tensor direction per pixel.

:func:`refine_with_image` aligns a camera with that evidence: every projected ground marking (lines, circles,
arcs) is sampled every few pixels inside the image, each sample searches along its normal for the nearest
marking pixel of the same direction, and a point-to-line least squares (each sample's projection moves along its
normal onto its match; the keypoints as the prior; k1 held near the start's) refines focal length, rotation,
position and k1 (kept only where the image determines it, else 0); a few rounds with a shrinking search
window, like an ICP. The refined camera is kept only when its alignment improves, the
keypoints still agree and no projected marking moved by more than a fraction of the nearest marking spacing
(so a camera never snaps to a neighbouring line).

Pure numpy / OpenCV; pixels are those of the image given (the Calibrator's 960-wide calibration frame).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache

import cv2
import numpy as np

from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.sanity import camera_problem
from pitchcal.camera import Camera
from pitchcal.geometry.least_squares import cluster_robust_standard_error
from pitchcal.geometry.projection import camera_frame
from pitchcal.geometry.rotations import rotation_matrices
from pitchcal.pitch import SOCCERNET_PITCH, Marking

__all__ = [
    "CONFIDENCE_COEFFICIENTS",
    "CONFIDENCE_FEATURES",
    "Alignment",
    "ImageRefineConfig",
    "ImageRefineOutcome",
    "MarkingEvidence",
    "alignment",
    "confidence_features",
    "image_confidence",
    "marking_evidence",
    "match_markings",
    "projected_samples",
    "refine_with_image",
]

GROUND_MARKINGS: tuple[Marking, ...] = tuple(m for m in Marking if not m.is_goal)


CALIBRATION_WIDTH = 960
"""The calibration frame: the image's aspect ratio at this width, where the engine's and the refinement's pixel
thresholds were tuned (SoccerNet's 960 x 540)."""


def calibration_size(image_wh: tuple[int, int]) -> tuple[int, int]:
    """(W, H) of the calibration frame of an image of ``image_wh``."""
    w, h = image_wh
    return CALIBRATION_WIDTH, max(2, int(round(CALIBRATION_WIDTH * h / w)))


def to_calibration_frame(image_bgr: np.ndarray) -> np.ndarray:
    """The image resized to its calibration frame (itself when already there)."""
    wh = calibration_size((image_bgr.shape[1], image_bgr.shape[0]))
    if (image_bgr.shape[1], image_bgr.shape[0]) == wh:
        return image_bgr
    return cv2.resize(image_bgr, wh, interpolation=cv2.INTER_AREA)


@dataclass(frozen=True)
class ImageRefineConfig:
    """Settings of the marking detector, the matching and the acceptance (pixels of a 960-wide frame).

    The acceptance limits were chosen on the real frames of the training clips (detections of the synthetic-only
    model, which never saw them), never on the held-out clips the README reports.

    Attributes:
        tophat_px: side of the top-hat's structuring element (wider than the widest marking, narrower than
            players' bodies).
        grass_only, grass_margin: keep only responses with grass (green above red and blue by ``grass_margin``
            grey levels, or by half the frame's typical greenness when that is less) within the structuring
            element: markings lie on grass, crowds and boards do not. The margin was chosen on the real frames of
            the training clips.
        min_response: grey levels a marking pixel's top-hat exceeds at least.
        relative: ... and at least this many robust standard deviations (MAD) above the frame's median response.
        sample_px: spacing of the samples along each projected marking.
        windows_px: the normal search half-widths of the rounds (shrinking).
        reach_px: a match's marking must continue this far along the sample's tangent on both sides.
        min_matches: fewer matched samples than this in a round stop the refinement.
        align_px, align_window_px: a projected sample is "on a marking" when the centre line of the marking found
            along its normal (searched within ``align_window_px``) lies within ``align_px`` (the alignment share).
        min_gain: the alignment share must grow by at least this for the refined camera to be kept.
        max_keypoint_growth_px: the keypoints' median error may grow by at most this.
        max_shift_px: the projected markings may move by at most this, median over the in-image samples (a
            neighbouring line is further away).
        keypoint_weight: weight of a keypoint's squared residual (x its confidence) against a marking sample's.
        loss_scale_px: soft-L1 scale of the residuals. k1_prior_sigma: prior of k1 around the start's value.
        k1_evidence_z, k1_cell_m: k1 is kept only where the image determines it: |k1| above this many standard
            errors, the error from the data alone with the samples in each ``k1_cell_m`` square of the pitch (and
            each keypoint) as one cluster of correlated residuals; otherwise the last round is solved again with
            k1 = 0 (a zoom lens on a narrow view bends the markings too little to tell k1 from the focal length).
            0 leaves k1 free in every frame (the behaviour before).
        max_iterations: Levenberg-Marquardt iterations per round. max_samples: matched samples used per round at most
            (evenly thinned). keypoint_inlier_px: keypoints further than this from the start
            camera are left out. limits: the sanity limits a refined camera must pass. agree_px: a keypoint
            agrees with the returned camera within this distance (a confidence feature).
    """

    tophat_px: int = 11
    grass_only: bool = True
    grass_margin: int = 20
    min_response: float = 10.0
    relative: float = 3.0
    sample_px: float = 6.0
    windows_px: tuple[float, ...] = (10.0, 4.0)
    reach_px: float = 3.0
    min_matches: int = 20
    align_px: float = 1.5
    align_window_px: float = 6.0
    min_gain: float = 0.005
    max_keypoint_growth_px: float = 5.0
    max_shift_px: float = 12.0
    keypoint_weight: float = 0.5
    loss_scale_px: float = 2.0
    k1_prior_sigma: float = 0.05
    k1_evidence_z: float = 3.0
    k1_cell_m: float = 15.0
    max_iterations: int = 6
    max_samples: int = 200
    keypoint_inlier_px: float = 10.0
    agree_px: float = 5.0
    limits: SolverConfig = field(default_factory=SolverConfig)


@dataclass(frozen=True)
class MarkingEvidence:
    """Per-pixel marking evidence of one image.

    Attributes:
        strength: (H, W) uint8 top-hat response (grey levels), 0 where below the threshold.
        threshold: the response threshold used for this frame.

    :meth:`direction` gives each pixel's ridge direction (structure tensor, computed on demand: the matching
    checks direction more cheaply, by the marking continuing along the sample's tangent).
    """

    strength: np.ndarray
    threshold: float

    @property
    def mask(self) -> np.ndarray:
        return self.strength > 0

    @cached_property
    def count(self) -> int:
        """The number of marking pixels."""
        return int(cv2.countNonZero(self.strength))

    def direction(self) -> np.ndarray:
        """(H, W) float32 ridge direction in radians (the line's tangent, modulo pi)."""
        gx = cv2.Sobel(self.strength, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(self.strength, cv2.CV_32F, 0, 1, ksize=3)  # float32 gradients of the uint8 response
        jxx = cv2.GaussianBlur(gx * gx, (0, 0), 1.5)
        jyy = cv2.GaussianBlur(gy * gy, (0, 0), 1.5)
        jxy = cv2.GaussianBlur(gx * gy, (0, 0), 1.5)
        return (0.5 * np.arctan2(2 * jxy, jxx - jyy) + np.pi / 2).astype(np.float32)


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


@dataclass(frozen=True)
class ImageRefineOutcome:
    """Result of :func:`refine_with_image`.

    Attributes:
        camera: the refined camera, or the start when the refinement was not kept (``accepted``; ``reason``).
        before, after: the alignment of the start and of the refined camera (``explained`` not computed).
        matches: matched marking samples of the last round.
        final: the alignment of the returned camera, with ``explained``.
        features: what the image says of the returned camera (:func:`image_confidence` reads them):
            ``on_marking``, ``explained``, ``samples``, ``keypoints`` (detections used), ``keypoints_agree`` (their
            share within ``agree_px``).
        distortion_estimated: whether the returned camera's k1 was estimated from this image (False: the
            refinement held it at 0, the image does not determine it); None when the refinement was not kept
            (the start camera's k1 is the solver's).
    """

    camera: Camera
    accepted: bool
    before: Alignment
    after: Alignment
    reason: str = ""
    matches: int = 0
    final: Alignment | None = None
    features: dict[str, float] = field(default_factory=dict)
    distortion_estimated: bool | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "accepted": self.accepted,
            "distortion_estimated": self.distortion_estimated,
            "reason": self.reason,
            "matches": self.matches,
            "before": self.before.to_dict(),
            "after": self.after.to_dict(),
            "final": None if self.final is None else self.final.to_dict(),
        }


def marking_evidence(image_bgr: np.ndarray, config: ImageRefineConfig = ImageRefineConfig()) -> MarkingEvidence:
    """Marking pixels of an image: white top-hat of ``min(R, G, B)``, thresholded by the frame's own statistics.

    Args:
        image_bgr: (H, W, 3) uint8 BGR.

    Returns:
        :class:`MarkingEvidence` in the image's pixels.
    """
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3), got {image_bgr.shape}")
    b, g, r = (cv2.extractChannel(image_bgr, i) for i in range(3))  # cheaper than cv2.split here
    lo, hi = cv2.min(b, r), cv2.max(b, r)
    lum = cv2.min(lo, g)
    k = max(3, int(round(config.tophat_px * image_bgr.shape[1] / 960)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    tophat = cv2.morphologyEx(lum, cv2.MORPH_TOPHAT, kernel)
    if config.grass_only:
        # grass: green above red and blue; a marking pixel has grass within the kernel (stands, boards do not)
        greenness = cv2.subtract(g, hi)  # min(g - r, g - b), saturated at 0
        # the pitch fills most of a broadcast frame's lower part: half its typical greenness is this frame's
        # grass margin (pale, yellowish or bluish grass is less green than the default margin)
        typical = float(np.median(greenness[greenness.shape[0] // 3 :: 4, ::4]))
        margin = max(3.0, min(float(config.grass_margin), 0.5 * typical))
        # greenness > margin (uint8 against a float margin: above floor(margin))
        grass = cv2.threshold(greenness, float(np.floor(margin)), 255, cv2.THRESH_BINARY)[1]
        near_grass = cv2.dilate(grass, kernel)
        if cv2.countNonZero(near_grass) > 0.05 * near_grass.size:  # hardly any grass: keep the whole frame
            tophat = cv2.bitwise_and(tophat, tophat, mask=near_grass)
    sub = tophat[::8, ::8].astype(np.float32)
    med = float(np.median(sub))
    mad = float(np.median(np.abs(sub - med))) * 1.4826
    thr = max(config.min_response, med + config.relative * max(mad, 1.0))
    strength = cv2.threshold(tophat, int(thr), 0, cv2.THRESH_TOZERO)[1]
    return MarkingEvidence(strength, thr)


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


def _soft_l1(r: np.ndarray, f: float) -> tuple[float, np.ndarray]:
    """Soft-L1 cost ``sum 2 f^2 (sqrt(1 + (r/f)^2) - 1)`` and its IRLS weights ``1 / sqrt(1 + (r/f)^2)``."""
    q = np.sqrt(1.0 + (r / f) ** 2)
    return float(np.sum(2.0 * f * f * (q - 1.0))), 1.0 / q


@dataclass(frozen=True)
class _Pose:
    """The refined parameters: focal length, rotation (world -> camera), centre and k1 (the solver's model)."""

    f: float
    rotation: np.ndarray
    centre: np.ndarray
    k1: float

    def moved(self, step: np.ndarray) -> _Pose:
        """Apply an update [df, dw (3), dC (3), dk1]; the rotation is updated on the left, ``exp([dw]x) R``."""
        dr = rotation_matrices(np.asarray(step[1:4], dtype=np.float64))
        return _Pose(self.f + step[0], dr @ self.rotation, self.centre + step[4:7], self.k1 + step[7])


@dataclass(frozen=True)
class _Rows:
    """The refinement's residual rows, each a fixed combination ``c . uv - target`` of one world point's
    projection: a marking sample's along its normal (point to line), a keypoint's x and y (weighted by its
    confidence). Kept per row, so a keypoint's point is projected twice and nothing is gathered per evaluation."""

    world: np.ndarray  # (M, 3)
    c: np.ndarray  # (M, 2)
    offset: np.ndarray  # (M,) c . principal point - target


def _rows(
    smp: Samples, matched: np.ndarray, world_kp: np.ndarray, pixels_kp: np.ndarray, wk: np.ndarray, pp: np.ndarray
) -> _Rows:
    normals = np.column_stack([-smp.tangents[:, 1], smp.tangents[:, 0]])
    n_k = len(world_kp)
    ck = np.zeros((2 * n_k, 2))
    ck[0::2, 0], ck[1::2, 1] = wk, wk  # x then y row of each keypoint
    c = np.concatenate([normals, ck])
    world = np.concatenate([smp.world, np.repeat(world_kp, 2, axis=0)])
    target = np.concatenate([np.einsum("pi,pi->p", normals, matched), (pixels_kp * wk[:, None]).ravel()])
    return _Rows(world, c, c @ pp - target)


def _row_residuals(
    pose: _Pose, rows: _Rows, with_jac: bool
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(M,) residuals ``c . uv - target``, their (M, 8) derivatives by [f, w (3), C (3), k1] and (M,) bool in
    front (depth > 1 mm).

    Analytic: ``pc = R (X - C)``, ``x = pc / z``, ``uv = f x (1 + k1 r^2) + pp``; with ``s = c . x`` the residual
    is ``f d s + offset``; a left rotation update moves ``pc`` by ``-[pc]x dw``, so d/dw = pc x (d/d pc) and the
    centre d/dC = -(d/d pc) R."""
    pc, front = camera_frame(rows.world, pose.rotation, pose.centre)
    z = pc[:, 2]
    inv_z = 1.0 / np.where(front, z, 1.0)
    x, y = pc[:, 0] * inv_z, pc[:, 1] * inv_z
    cx, cy = rows.c[:, 0], rows.c[:, 1]
    r2 = x * x + y * y
    f, k1 = pose.f, pose.k1
    d = 1.0 + k1 * r2
    s = cx * x + cy * y
    r = f * d * s + rows.offset
    if not with_jac:
        return r, None, front
    # c^T d(uv)/d(x, y), then through x = X / Z, y = Y / Z
    bx = f * (cx * d + 2 * k1 * x * s)
    by = f * (cy * d + 2 * k1 * y * s)
    g = np.empty_like(pc)
    g[:, 0], g[:, 1] = bx * inv_z, by * inv_z
    g[:, 2] = -(g[:, 0] * x + g[:, 1] * y)
    jac = np.empty((len(r), 8))
    jac[:, 0] = d * s
    px, py, pz = pc[:, 0], pc[:, 1], pc[:, 2]  # pc x g, by hand (np.cross costs more than the rest)
    gx, gy, gz = g[:, 0], g[:, 1], g[:, 2]
    jac[:, 1], jac[:, 2], jac[:, 3] = py * gz - pz * gy, pz * gx - px * gz, px * gy - py * gx
    jac[:, 4:7] = -(g @ pose.rotation)
    jac[:, 7] = f * r2 * s
    return r, jac, front


def _solve(
    camera: Camera,
    smp: Samples,
    matched: np.ndarray,
    world_kp: np.ndarray,
    pixels_kp: np.ndarray,
    weight_kp: np.ndarray,
    image_wh: tuple[int, int],
    config: ImageRefineConfig,
    fix_k1: bool = False,
) -> tuple[Camera, float]:
    """Point-to-line refinement by a robust (IRLS soft-L1) Levenberg-Marquardt with analytic derivatives: each
    matched sample's projection moves along its (fixed) normal onto its marking pixel, keypoints pull with their
    confidence, k1 has a prior towards the start's value (``fix_k1``: k1 held at 0). Returns the camera and the
    data's standard error of k1
    (:func:`~pitchcal.geometry.least_squares.cluster_robust_standard_error`; inf with ``fix_k1``)."""
    pp = np.array([image_wh[0] / 2, image_wh[1] / 2])
    rows = _rows(smp, matched, world_kp, pixels_kp, np.sqrt(config.keypoint_weight * weight_kp), pp)
    k1_0 = 0.0 if fix_k1 else float(camera.distortion[0])
    sigma = config.k1_prior_sigma
    prior_jac = np.zeros((1, 8))
    prior_jac[0, 7] = 0.0 if fix_k1 else 1.0 / sigma

    def residuals(pose: _Pose, with_jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        r, jac, front = _row_residuals(pose, rows, with_jac)
        r = np.append(np.where(front, r, 0.0), (pose.k1 - k1_0) / sigma)
        if jac is None:
            return r, None
        jac[~front] = 0.0
        if fix_k1:
            jac[:, 7] = 0.0
        return r, np.concatenate([jac, prior_jac])

    pose = _Pose(camera.fx, camera.rotation, camera.position.astype(np.float64), k1_0)
    r, j = residuals(pose, True)
    cost, w = _soft_l1(r, config.loss_scale_px)
    lam = 1e-3
    for _ in range(config.max_iterations):
        assert j is not None
        jw = j * w[:, None]
        a = jw.T @ j
        g = jw.T @ r
        diag = np.maximum(np.diag(a), 1e-12)
        improved = False
        for _ in range(6):
            try:
                step = -np.linalg.solve(a + np.diag(lam * diag), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            trial = pose.moved(step)
            r_new, _ = residuals(trial, False)
            cost_new, w_new = _soft_l1(r_new, config.loss_scale_px)
            if cost_new < cost:
                converged = cost - cost_new < 1e-6 * cost
                pose, cost, w = trial, cost_new, w_new
                r, j = residuals(pose, True)
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 4
        if not improved or converged:
            break
    se = float("inf")
    if not fix_k1 and j is not None:
        n = len(r) - 1  # the data rows (the last is the prior's)
        se = cluster_robust_standard_error(
            j[:n], r[:n], w[:n], _k1_clusters(rows, len(smp), config.k1_cell_m), 7
        )
    dist = np.zeros(12)
    dist[0] = pose.k1
    return Camera(fx=pose.f, fy=pose.f, cx=pp[0], cy=pp[1], rotation=pose.rotation, position=pose.centre,
                  distortion=dist), se  # fmt: skip


def _k1_clusters(rows: _Rows, n_samples: int, cell_m: float) -> np.ndarray:
    """(M,) cluster ids of the rows: marking samples by the ``cell_m`` square of the pitch they lie in, each
    keypoint (its x and y rows) on its own."""
    cell = np.floor(rows.world[:n_samples, :2] / cell_m).astype(np.int64)
    sample_ids = (cell[:, 0] + 1000) * 2000 + (cell[:, 1] + 1000)
    keypoint_ids = 10**8 + np.arange(len(rows.world) - n_samples) // 2
    return np.concatenate([sample_ids, keypoint_ids])


def _median_shift(a: Camera, b: Camera, image_wh: tuple[int, int]) -> float:
    """The median movement (px) of the in-image projected marking samples between two cameras (the far,
    extrapolated parts of a view move more, so the median, not the maximum, tells a snap to another line)."""
    world = _world_polylines()[0][::4]
    ua, ub = a.pitch_to_image(world), b.pitch_to_image(world)
    w, h = image_wh
    vis = np.isfinite(ua).all(1) & (ua[:, 0] >= 0) & (ua[:, 0] < w) & (ua[:, 1] >= 0) & (ua[:, 1] < h)
    if not vis.any():
        return 0.0
    d = np.linalg.norm(ua[vis] - ub[vis], axis=1)
    return float(np.median(np.where(np.isfinite(d), d, np.inf)))


def _rejection(
    start: Camera,
    refined: Camera,
    alignments: tuple[Alignment, Alignment],
    inlier_errors: tuple[np.ndarray, np.ndarray],
    image_wh: tuple[int, int],
    config: ImageRefineConfig,
) -> str:
    """Why ``refined`` is not kept over ``start`` ("" when it is): it must align better with the marking pixels by
    ``min_gain``, keep the start's keypoint inliers (median error growth within ``max_keypoint_growth_px``) and
    not move the image of the pitch by more than ``max_shift_px`` (a jump to another marking)."""
    before, after = alignments
    med0, med1 = (float(np.median(e)) if len(e) else 0.0 for e in inlier_errors)
    if after.on_marking < before.on_marking + config.min_gain:
        return f"alignment {before.on_marking:.3f} -> {after.on_marking:.3f}"
    if med1 > med0 + config.max_keypoint_growth_px:
        return f"keypoints {med0:.2f} -> {med1:.2f} px"
    shift = _median_shift(start, refined, image_wh)
    return f"moved {shift:.1f} px" if shift > config.max_shift_px else ""


def refine_with_image(
    camera: Camera,
    keypoints: np.ndarray,
    image_bgr: np.ndarray | None = None,
    config: ImageRefineConfig = ImageRefineConfig(),
    evidence: MarkingEvidence | None = None,
    keypoint_confidence_min: float = 0.2,
) -> ImageRefineOutcome:
    """Refine a camera against the image's marking pixels, keypoints as the prior (module docstring).

    Args:
        camera: the start, in pixels of the image.
        keypoints: (57, 3) x, y, confidence of the detected keypoints (NaN = missing), same pixels.
        image_bgr: (H, W, 3) uint8; or give ``evidence`` computed before.

    Returns:
        :class:`ImageRefineOutcome`; the start camera when the refinement is not kept.
    """
    if evidence is None:
        if image_bgr is None:
            raise ValueError("give image_bgr or evidence")
        evidence = marking_evidence(image_bgr, config)
    h, w = evidence.strength.shape
    image_wh = (w, h)
    kp = np.asarray(keypoints, dtype=np.float64)
    use = np.all(np.isfinite(kp[:, :2]), axis=1) & (np.nan_to_num(kp[:, 2]) >= keypoint_confidence_min)
    world, pixels, conf = SOCCERNET_PITCH.keypoints[use], kp[use, :2], kp[use, 2]
    kp_err0 = camera.reprojection_errors(world, pixels)
    inl = kp_err0 < config.keypoint_inlier_px

    def finish(out_cam: Camera, accepted: bool, after: Alignment, reason: str, n: int) -> ImageRefineOutcome:
        # the returned camera is the refined one (its alignment is ``after``) or the start (``before``, whose
        # search is done: only the share of marking pixels it explains is still missing)
        if accepted:
            final, err = after, out_cam.reprojection_errors(world, pixels)
        else:
            final = replace(before, explained=_explained(start_samples, evidence, config))
            err = kp_err0
        features = {
            "on_marking": final.on_marking,
            "explained": final.explained,
            "samples": float(final.samples),
            "keypoints": float(len(err)),
            "keypoints_agree": float(np.mean(err < config.agree_px)) if len(err) else 0.0,
        }
        return ImageRefineOutcome(out_cam, accepted, before, after, reason, n, final, features)

    start_samples = projected_samples(camera, image_wh, config.sample_px)
    if len(start_samples) == 0:
        before = Alignment(0, 0.0, 0.0)
        return finish(camera, False, before, "no marking in view", 0)
    start_table, shared = _start_table(evidence, start_samples, config)
    before = _aligned(start_samples, evidence, config, False, start_table)
    cam = camera
    n_matches = 0
    k1_se = float("inf")
    last: tuple[Samples, np.ndarray] | None = None
    for window in config.windows_px:
        if cam is camera and shared:
            smp, matched = _matched(start_samples, start_table, window)
        else:
            smp, matched = match_markings(cam, evidence, window, config)
        n_matches = len(smp)
        if n_matches < config.min_matches:
            break
        if n_matches > config.max_samples:
            pick = np.linspace(0, n_matches - 1, config.max_samples).astype(int)
            smp = smp.take(pick)
            matched = matched[pick]
        cam, k1_se = _solve(cam, smp, matched, world[inl], pixels[inl], conf[inl], image_wh, config)
        last = (smp, matched)
        if camera_problem(cam, config.limits) is not None:
            return finish(camera, False, before, "implausible camera", n_matches)
    if cam is camera or last is None:
        return finish(camera, False, before, f"too few matches ({n_matches})", n_matches)
    k1_free = config.k1_evidence_z <= 0 or abs(float(cam.distortion[0])) > config.k1_evidence_z * k1_se
    if not k1_free:  # the image does not determine k1: the last round again, k1 held at 0
        cam, _ = _solve(cam, *last, world[inl], pixels[inl], conf[inl], image_wh, config, fix_k1=True)
        if camera_problem(cam, config.limits) is not None:
            return finish(camera, False, before, "implausible camera", n_matches)
    after = alignment(cam, evidence, config)
    kp_err1 = cam.reprojection_errors(world, pixels)
    reason = _rejection(camera, cam, (before, after), (kp_err0[inl], kp_err1[inl]), image_wh, config)
    if reason:
        return finish(camera, False, after, reason, n_matches)
    return replace(finish(cam, True, after, "", n_matches), distortion_estimated=k1_free)



class ImageJudge:
    """Candidate cameras judged by the image, for ``calibrate(judge=...)``: the calibrated probability that a
    camera is right once refined against the marking pixels (:func:`refine_with_image`, the engine's own
    confidence left out: the candidates are compared on the image alone). Outcomes are kept, so the camera the
    engine finally returns is not refined twice (:meth:`refine`).

    Args:
        keypoints: (57, 3) the detected keypoints, in the image's pixels.
        image_bgr: (H, W, 3) uint8; or give ``evidence`` computed before.
    """

    def __init__(
        self,
        keypoints: np.ndarray,
        image_bgr: np.ndarray | None = None,
        config: ImageRefineConfig = ImageRefineConfig(),
        evidence: MarkingEvidence | None = None,
    ) -> None:
        if evidence is None and image_bgr is None:
            raise ValueError("give image_bgr or evidence")
        self._image = image_bgr
        self._evidence = evidence
        self.keypoints = keypoints
        self.config = config
        self.calls = 0
        self.seconds = 0.0
        """Time spent on the image: the marking evidence and each candidate's refinement (for cost accounting)."""
        self._outcomes: dict[bytes, ImageRefineOutcome] = {}

    @property
    def evidence(self) -> MarkingEvidence:
        """The image's marking evidence, made on first use (a frame the engine finds no camera for needs none)."""
        if self._evidence is None:
            assert self._image is not None
            t = time.perf_counter()
            self._evidence = marking_evidence(self._image, self.config)
            self.seconds += time.perf_counter() - t
        return self._evidence

    def refine(self, camera: Camera) -> ImageRefineOutcome:
        """:func:`refine_with_image` of ``camera`` (computed once per camera)."""
        key = np.concatenate(
            [[camera.fx, camera.fy, camera.cx, camera.cy], camera.rotation.ravel(), camera.position,
             camera.distortion]
        ).tobytes()  # fmt: skip
        if key not in self._outcomes:
            evidence = self.evidence
            t = time.perf_counter()
            self._outcomes[key] = refine_with_image(camera, self.keypoints, None, self.config, evidence)
            self.seconds += time.perf_counter() - t
        return self._outcomes[key]

    def __call__(self, camera: Camera) -> float:
        self.calls += 1
        return image_confidence(confidence_features(self.refine(camera).features, 0.0))


CONFIDENCE_FEATURES: tuple[str, ...] = (
    "on_marking", "explained", "keypoints_agree", "log_keypoints", "log_samples", "engine_confidence",
)  # fmt: skip
"""The inputs of the image confidence, in the order of :data:`CONFIDENCE_COEFFICIENTS` (after the intercept)."""

CONFIDENCE_COEFFICIENTS: tuple[float, ...] = (-9.0704, 4.5074, 1.6481, 2.1650, 1.6949, 0.1444, 0.7936)
"""Logistic map (intercept first) from :func:`confidence_features` to the probability that the camera is right
(every hand-labelled point within 10 px): fitted by ``bench/confidence.py`` on the 237 cameras the synthetic-only
model found on the real training clips (frames it never saw), never on the held-out clips it is checked on."""


def confidence_features(features: dict[str, float], engine_confidence: float) -> np.ndarray:
    """(F,) the inputs of :func:`image_confidence` from an outcome's ``features`` and the engine's confidence."""
    return np.array(
        [
            features.get("on_marking", 0.0),
            np.nan_to_num(features.get("explained", 0.0)),
            features.get("keypoints_agree", 0.0),
            np.log1p(features.get("keypoints", 0.0)),
            np.log1p(features.get("samples", 0.0)),
            float(engine_confidence),
        ]
    )


def image_confidence(x: np.ndarray, coefficients: np.ndarray | tuple[float, ...] | None = None) -> float:
    """The probability that the camera is right, from :func:`confidence_features` (logistic map)."""
    w = np.asarray(CONFIDENCE_COEFFICIENTS if coefficients is None else coefficients, dtype=np.float64)
    z = float(w[0] + np.dot(w[1:], np.asarray(x, dtype=np.float64)))
    return float(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))))
