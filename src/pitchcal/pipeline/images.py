"""The one image reader: a path or an array -> an (H, W, 3) uint8 BGR image, or the reason there is none.

Every pitchcal command and API reads images here (and writes PNGs with :func:`write_png`) (a folder run, the video overlay, the benches), so the rules
for odd inputs (grey, alpha, 16-bit, float in [0, 1], RGB arrays) live in one place.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pitchcal._io import atomic_write

__all__ = ["MIN_IMAGE_SIDE", "ImageInput", "default_id", "load_image", "read_image", "write_png"]

MIN_IMAGE_SIDE = 16
"""Images smaller than this (either side) cannot show a pitch the model could read: IMAGE_TOO_SMALL."""

ImageInput = np.ndarray | str | Path


def read_image(path: str | Path) -> np.ndarray:
    """A file -> (H, W, 3) uint8 BGR (8-bit, grey and alpha converted). Raises ``ValueError`` with the reason."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no such file: {p}")
    data = np.fromfile(str(p), dtype=np.uint8)  # np.fromfile + imdecode: non-ASCII paths work on every OS
    try:
        img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    except cv2.error as e:  # e.g. a header claiming more pixels than OpenCV decodes (CV_IO_MAX_IMAGE_PIXELS)
        raise ValueError(f"not an image OpenCV can decode: {p.name} ({' '.join(str(e).split())[-80:]})") from None
    if img is None:
        raise ValueError(f"not an image OpenCV can decode: {p.name}")
    return img


def load_image(item: ImageInput, color_order: str = "bgr") -> np.ndarray:
    """A path or an array -> (H, W, 3) uint8 BGR. Raises ``ValueError`` with the reason when impossible.

    Arrays: (H, W) grey, (H, W, 3) or (H, W, 4) (alpha dropped), any dtype (floats at most 1.0 are taken as
    [0, 1]); ``color_order`` says whether an array is ``bgr`` (OpenCV's) or ``rgb``. Files are always BGR.
    """
    if isinstance(item, (str, Path)):
        return read_image(item)
    img = np.asarray(item)
    if img.ndim == 2:
        img = cv2.cvtColor(img.astype(np.uint8) if img.dtype != np.uint8 else img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3) image array, got shape {img.shape}")
    if img.shape[2] == 4:
        img = img[:, :, :3]
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and np.nanmax(img, initial=0.0) <= 1.0:
            img = img * 255.0
        img = np.clip(np.nan_to_num(img), 0, 255).astype(np.uint8)
    if color_order.lower() == "rgb":
        img = img[:, :, ::-1]
    elif color_order.lower() != "bgr":
        raise ValueError(f"color_order must be 'bgr' or 'rgb', got {color_order!r}")
    return np.ascontiguousarray(img)


def default_id(item: ImageInput, i: int) -> str:
    """A result's id when the caller gives none: a path's stem, else the position ``i`` as a string."""
    return Path(item).stem if isinstance(item, (str, Path)) else str(i)


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Encode a BGR image as PNG and write it atomically; ValueError when OpenCV cannot encode it."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError(f"cannot encode {Path(path).name}")
    atomic_write(path, buf.tobytes())
