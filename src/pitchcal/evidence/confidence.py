"""The image confidence: a logistic map from what the image says of a camera to the probability that it is right."""

from __future__ import annotations

import numpy as np

__all__ = [
    "CONFIDENCE_COEFFICIENTS",
    "CONFIDENCE_FEATURES",
    "confidence_features",
    "image_confidence",
]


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
