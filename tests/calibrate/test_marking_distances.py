"""Point-to-marking distances of the refinement, against a brute-force computation on the projected markings."""

from __future__ import annotations

import numpy as np

from factories import broadcast_cameras
from pitchcal.calibrate import SolverConfig
from pitchcal.calibrate.refine import marking_distances, marking_samples
from pitchcal.pitch import Marking


def _brute_force(camera, marking: Marking, pts: np.ndarray, config: SolverConfig) -> np.ndarray:
    """Distance of each point to the polyline of the marking's projected samples, one segment at a time."""
    samples = marking_samples(marking, config.refine_line_samples, config.refine_circle_samples)
    uv, _ = camera.project(samples)
    out = []
    for p in pts:
        best = np.inf
        for a, b in zip(uv[:-1], uv[1:], strict=True):
            t = np.clip(np.dot(p - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
        out.append(best)
    return np.array(out)


def test_distances_are_the_brute_force_ones_in_the_markings_order() -> None:
    """Lines and arcs mixed, in an order that is neither lines-first nor the pitch's: each point's distance to its
    own marking's projection, in the input order (fails if the markings were grouped and not put back, or a
    point were measured against another marking's polyline)."""
    cam = broadcast_cameras(1)[0]
    d = np.zeros(12)
    d[0] = -0.05  # curved projections: the polyline, not a straight line, is what the points are measured to
    cam = type(cam)(fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy, rotation=cam.rotation, position=cam.position, distortion=d)
    config = SolverConfig()
    rng = np.random.default_rng(5)
    markings = {}
    for m in (Marking.CIRCLE_CENTRAL, Marking.MIDDLE_LINE, Marking.CIRCLE_LEFT, Marking.SIDE_LINE_TOP):
        samples = marking_samples(m, config.refine_line_samples, config.refine_circle_samples)
        uv, ok = cam.project(samples)
        uv = uv[ok]
        markings[m] = uv[rng.integers(0, len(uv), 6)] + rng.normal(0, 4.0, (6, 2))
    got = marking_distances(cam, markings, config)
    want = np.concatenate([_brute_force(cam, m, p, config) for m, p in markings.items()])
    assert got.shape == (24,)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert got.max() > 1.0  # the noise moved the points off their markings
