"""Refinement of a camera against the image's marking pixels, the keypoints as the prior.

:func:`refine_with_image` aligns a camera with the marking evidence: every projected ground marking (lines, circles,
arcs) is sampled every few pixels inside the image, each sample searches along its normal for the nearest
marking pixel of the same direction, and a point-to-line least squares (each sample's projection moves along its
normal onto its match; the keypoints as the prior; k1 held near the start's) refines focal length, rotation,
position and k1 (kept only where the image determines it, else 0); a few rounds with a shrinking search
window, like an ICP. The refined camera is kept only when its alignment improves, the
keypoints still agree and no projected marking moved by more than a fraction of the nearest marking spacing
(so a camera never snaps to a neighbouring line).

Pure numpy / OpenCV; pixels are those of the image given (the Calibrator's calibration frame,
:mod:`~pitchcal.evidence.frame`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from pitchcal.calibrate.sanity import camera_problem
from pitchcal.camera import Camera
from pitchcal.evidence.config import ImageRefineConfig
from pitchcal.evidence.markings import MarkingEvidence, marking_evidence
from pitchcal.evidence.sampling import (
    Alignment,
    Samples,
    _aligned,
    _explained,
    _matched,
    _start_table,
    _world_polylines,
    alignment,
    match_markings,
    projected_samples,
)
from pitchcal.geometry.least_squares import cluster_robust_standard_error
from pitchcal.geometry.projection import camera_frame
from pitchcal.geometry.rotations import rotation_matrices
from pitchcal.pitch import SOCCERNET_PITCH

__all__ = [
    "ImageRefineOutcome",
    "refine_with_image",
]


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
            refinement held it at 0, the image does not determine it, or at the start's value,
            :attr:`~pitchcal.evidence.ImageRefineConfig.hold_k1`); None when the refinement was not kept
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
    k1_held: float | None = None,
) -> tuple[Camera, float]:
    """Point-to-line refinement by a robust (IRLS soft-L1) Levenberg-Marquardt with analytic derivatives: each
    matched sample's projection moves along its (fixed) normal onto its marking pixel, keypoints pull with their
    confidence, k1 has a prior towards the start's value (``k1_held``: k1 held at that value). Returns the camera
    and the data's standard error of k1
    (:func:`~pitchcal.geometry.least_squares.cluster_robust_standard_error`; inf with ``k1_held``)."""
    pp = np.array([image_wh[0] / 2, image_wh[1] / 2])
    rows = _rows(smp, matched, world_kp, pixels_kp, np.sqrt(config.keypoint_weight * weight_kp), pp)
    fix_k1 = k1_held is not None
    k1_0 = float(camera.distortion[0]) if k1_held is None else k1_held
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
    held = float(camera.distortion[0]) if config.hold_k1 else None  # k1 of every round, when held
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
        cam, k1_se = _solve(cam, smp, matched, world[inl], pixels[inl], conf[inl], image_wh, config, held)
        last = (smp, matched)
        if camera_problem(cam, config.limits) is not None:
            return finish(camera, False, before, "implausible camera", n_matches)
    if cam is camera or last is None:
        return finish(camera, False, before, f"too few matches ({n_matches})", n_matches)
    k1_free = held is None and (
        config.k1_evidence_z <= 0 or abs(float(cam.distortion[0])) > config.k1_evidence_z * k1_se
    )
    if held is None and not k1_free:  # the image does not determine k1: the last round again, k1 held at 0
        cam, _ = _solve(cam, *last, world[inl], pixels[inl], conf[inl], image_wh, config, k1_held=0.0)
        if camera_problem(cam, config.limits) is not None:
            return finish(camera, False, before, "implausible camera", n_matches)
    after = alignment(cam, evidence, config)
    kp_err1 = cam.reprojection_errors(world, pixels)
    reason = _rejection(camera, cam, (before, after), (kp_err0[inl], kp_err1[inl]), image_wh, config)
    if reason:
        return finish(camera, False, after, reason, n_matches)
    return replace(finish(cam, True, after, "", n_matches), distortion_estimated=k1_free)
