"""Heatmap codecs: keypoints and line extremities <-> Gaussian (or blurred-blob) heatmaps, and lines <-> ridge
maps (batched). Decoding is numpy (inference needs no torch); encoding, which only training calls, builds
torch tensors and imports torch when it runs.

Dimension letters: N images, K keypoints (57), L lines (23); the model input is [w, h] pixels, the heatmap
[W, H] cells with ``W = ceil(w / stride)``, ``H = ceil(h / stride)``.

Pixel convention (owned here, both directions): pixel coordinates are continuous with integer values at pixel
centres (as :mod:`pitchcal.camera`), x right, y down. Heatmap cell ``(i, j)`` covers input pixels
``[stride·i, stride·(i+1))``, so its centre is the input pixel ``stride·i + (stride − 1)/2``::

    u = (x + 0.5) / stride − 0.5        x = (u + 0.5) · stride − 0.5

The same half-pixel rule maps points when an image is resized (:func:`resize_points`, as ``cv2.resize``). No
other module turns heatmap cells into pixels.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from pitchcal.pitch import NUM_KEYPOINTS, NUM_LINES

if TYPE_CHECKING:
    import torch

__all__ = [
    "CodecConfig",
    "KeypointCodec",
    "LineCodec",
    "LineRidgeCodec",
    "argmax_2d",
    "as_numpy",
    "line_codec",
    "refine_log_quadratic",
    "resize_points",
]

REFINEMENTS = ("log_quadratic", "none")
TARGETS = ("gaussian", "blob")
LINE_SCHEMES = ("extremities", "ridge")


@dataclass(frozen=True)
class CodecConfig:
    """One encoding scheme, given to both the target generator and the decoder.

    Attributes:
        stride: input pixels per heatmap cell (2 for keypoints, 4 for lines).
        sigma: Gaussian peak standard deviation in heatmap cells (3 for keypoints, 4 for lines).
        margin_px: points up to this many input pixels outside the image are still drawn (their peak is
            partly visible); farther points are absent (all-zero map).
        refine: sub-pixel refinement after the arg-max: ``log_quadratic`` (a parabola through the log of the
            3 cells around the peak on each axis; exact for a Gaussian) or ``none``.
        suppress_sigma: lines only: the second peak is searched after multiplying the map by
            ``1 − exp(−d²/2σ²)`` around the first peak (cells).
        target: the peak drawn at each point by the encoder (decoding is the same for both):
            ``gaussian`` (sigma above) or ``blob``, the paper's first line-model stage: the point's cell and its
            8 neighbours set to the peak value, then blurred - here a 3x3-cell box centred on the exact,
            sub-cell point, convolved with a Gaussian of ``blob_sigma`` cells and scaled to peak 1, so it keeps
            sub-cell information and its arg-max + refinement decodes to the point.
        blob_sigma: the blur of the ``blob`` target, in cells.
        scheme: lines only: ``extremities`` (:class:`LineCodec`, the paper's: a peak at each end of a visible
            segment) or ``ridge`` (:class:`LineRidgeCodec`: a Gaussian ridge of ``sigma`` cells along the whole
            visible segment, decoded by a weighted line fit; what a head on a shared keypoint backbone learns).
        ridge_threshold: ridge scheme: cells at or above this value are the line's support.
        min_cells: ridge scheme: fewer support cells than this is no line.
    """

    stride: int = 2
    sigma: float = 3.0
    margin_px: float = 0.0
    refine: str = "log_quadratic"
    suppress_sigma: float = 6.0
    target: str = "gaussian"
    blob_sigma: float = 1.0
    scheme: str = "extremities"
    ridge_threshold: float = 0.5
    min_cells: int = 6

    def __post_init__(self) -> None:
        if self.scheme not in LINE_SCHEMES:
            raise ValueError(f"scheme must be one of {LINE_SCHEMES}, got {self.scheme!r}")
        if not 0.0 < self.ridge_threshold < 1.0 or self.min_cells < 2:
            raise ValueError(f"ridge_threshold must be in (0, 1) and min_cells >= 2, got {self.ridge_threshold}, "
                             f"{self.min_cells}")
        if self.stride < 1 or self.sigma <= 0:
            raise ValueError(f"stride must be >= 1 and sigma > 0, got {self.stride}, {self.sigma}")
        if self.refine not in REFINEMENTS:
            raise ValueError(f"refine must be one of {REFINEMENTS}, got {self.refine!r}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.target!r}")
        if self.blob_sigma <= 0:
            raise ValueError(f"blob_sigma must be > 0, got {self.blob_sigma}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def resize_points(points: np.ndarray, src_wh: tuple[int, int], dst_wh: tuple[int, int]) -> np.ndarray:
    """Pixel coordinates after resizing an image from ``src_wh`` to ``dst_wh`` (the ``cv2.resize`` rule).

    Args:
        points: (..., 2) float pixels in the ``src_wh`` image (NaN stays NaN).

    Returns:
        (..., 2) float64 pixels in the ``dst_wh`` image: ``x' = (x + 0.5)·w'/w − 0.5``.

    >>> resize_points(np.array([[959.0, 0.0]]), (960, 540), (480, 270)).tolist()
    [[479.0, -0.25]]
    """
    p = np.asarray(points, dtype=np.float64)
    s = np.array([dst_wh[0] / src_wh[0], dst_wh[1] / src_wh[1]])
    return (p + 0.5) * s - 0.5


def _as_tensor(x: Any, device: Any = None) -> torch.Tensor:
    import torch

    t = x if isinstance(x, torch.Tensor) else torch.from_numpy(np.asarray(x, dtype=np.float32))
    return t.to(device=device, dtype=torch.float32)


def as_numpy(maps: Any) -> np.ndarray:
    """A model output (numpy array or torch tensor, any device and float type) -> float32 numpy array."""
    if hasattr(maps, "detach"):
        maps = maps.detach().float().cpu().numpy()
    return np.asarray(maps, dtype=np.float32)


def argmax_2d(heatmaps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-channel arg-max of (N, C, H, W) maps -> ``(ix, iy, value)``, each (N, C) (int64, int64, float32).

    >>> m = np.zeros((1, 1, 3, 4), np.float32); m[0, 0, 2, 1] = 1.0
    >>> [a.tolist() for a in argmax_2d(m)]
    [[[1]], [[2]], [[1.0]]]
    """
    n, c, h, w = heatmaps.shape
    flat = heatmaps.reshape(n, c, h * w)
    idx = flat.argmax(axis=-1)
    value = np.take_along_axis(flat, idx[..., None], axis=-1)[..., 0]
    return idx % w, idx // w, value


def _gather(heatmaps: np.ndarray, ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    """The (N, C) map values at cells (ix, iy), clamped to the map."""
    n, c, h, w = heatmaps.shape
    flat = np.clip(iy, 0, h - 1) * w + np.clip(ix, 0, w - 1)
    return np.take_along_axis(heatmaps.reshape(n, c, h * w), flat.reshape(n, c, 1), axis=-1).reshape(n, c)


_NEIGHBOURS = np.array([(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)])


def _hill_climb(
    heatmaps: np.ndarray, ix: np.ndarray, iy: np.ndarray, steps: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Move (N, C) cells to the largest of their 3x3 neighbours ``steps`` times (to the local maximum)."""
    n, c, h, w = heatmaps.shape
    flat_maps = heatmaps.reshape(n, c, h * w)
    for _ in range(steps):
        cx = np.clip(ix[..., None] + _NEIGHBOURS[:, 0], 0, w - 1)
        cy = np.clip(iy[..., None] + _NEIGHBOURS[:, 1], 0, h - 1)
        vals = np.take_along_axis(flat_maps, (cy * w + cx).reshape(n, c, 9), axis=-1)
        best = vals.argmax(axis=-1)[..., None]
        ix, iy = np.take_along_axis(cx, best, -1)[..., 0], np.take_along_axis(cy, best, -1)[..., 0]
    return ix, iy, _gather(heatmaps, ix, iy)


def refine_log_quadratic(
    heatmaps: np.ndarray, ix: np.ndarray, iy: np.ndarray, eps: float = 1e-10
) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel peak positions from a parabola through the log of 3 cells per axis around the arg-max.

    The log of a Gaussian is a parabola, so a sampled Gaussian peak is recovered exactly. At the map's border
    the 3 cells are shifted inside (one-sided fit). The result stays within one cell of the arg-max.

    Args:
        heatmaps: (N, C, H, W) non-negative maps (float32). ix, iy: (N, C) int64 arg-max cells.

    Returns:
        ``(x, y)``: (N, C) float32 peak positions in cells.

    >>> g = np.exp(-((np.arange(9.0) - 4.3) ** 2) / 8).astype(np.float32)[None, None, None, :]
    >>> round(float(refine_log_quadratic(g, np.array([[4]]), np.array([[0]]))[0][0, 0]), 4)
    4.3
    """
    heatmaps = np.asarray(heatmaps, dtype=np.float32)
    n, c, h, w = heatmaps.shape
    out = []
    for i, j, size, axis in ((ix, iy, w, 0), (iy, ix, h, 1)):
        fi = i.astype(np.float32)
        if size < 3:
            out.append(fi)
            continue
        centre = np.clip(i, 1, size - 2)

        def at(k: np.ndarray, j: np.ndarray = j, axis: int = axis) -> np.ndarray:
            cells = _gather(heatmaps, k, j) if axis == 0 else _gather(heatmaps, j, k)
            return np.log(np.maximum(cells, np.float32(eps)))

        a, b, cc = at(centre - 1), at(centre), at(centre + 1)
        denom = a - 2 * b + cc
        ok = denom < -1e-6
        offset = np.where(ok, np.float32(0.5) * (a - cc) / np.where(ok, denom, np.float32(1.0)), np.float32(0.0))
        pos = np.clip(centre.astype(np.float32) + offset, fi - 1, fi + 1)
        out.append(np.where(ok, pos, fi).astype(np.float32))
    return out[0], out[1]


def _gaussians(cells: torch.Tensor, visible: torch.Tensor, wh: tuple[int, int], sigma: float) -> torch.Tensor:
    """(N, P, 2) peak cells, (N, P) bool -> (N, P, H, W) separable Gaussians of amplitude 1 (0 where hidden)."""
    import torch

    w, h = wh
    xs = torch.arange(w, dtype=torch.float32, device=cells.device)
    ys = torch.arange(h, dtype=torch.float32, device=cells.device)
    u = torch.nan_to_num(cells[..., 0], nan=-1e4)
    v = torch.nan_to_num(cells[..., 1], nan=-1e4)
    gx = torch.exp(-((xs - u[..., None]) ** 2) / (2 * sigma**2))
    gy = torch.exp(-((ys - v[..., None]) ** 2) / (2 * sigma**2))
    g = gy[..., :, None] * gx[..., None, :]
    return g * visible[..., None, None].float()


def _blobs(cells: torch.Tensor, visible: torch.Tensor, wh: tuple[int, int], sigma: float) -> torch.Tensor:
    """(N, P, 2) point cells, (N, P) bool -> (N, P, H, W) blurred 3x3-cell blobs of peak 1 (0 where hidden).

    Per axis ``b(x) = Φ((x − u + 1.5)/σ) − Φ((x − u − 1.5)/σ)`` (a 3-cell box centred on u, blurred), divided
    by its peak ``b(u) = erf(1.5 / (σ√2))``; the 2D blob is the product of both axes (separable).
    """
    import torch

    w, h = wh
    xs = torch.arange(w, dtype=torch.float32, device=cells.device)
    ys = torch.arange(h, dtype=torch.float32, device=cells.device)
    u = torch.nan_to_num(cells[..., 0], nan=-1e4)
    v = torch.nan_to_num(cells[..., 1], nan=-1e4)
    k = 1.0 / (sigma * math.sqrt(2.0))
    peak = math.erf(1.5 * k)

    def axis(t: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        d = t - c[..., None]
        return 0.5 * (torch.erf((d + 1.5) * k) - torch.erf((d - 1.5) * k)) / peak

    g = axis(ys, v)[..., :, None] * axis(xs, u)[..., None, :]
    return g * visible[..., None, None].float()


class _Codec:
    def __init__(self, config: CodecConfig):
        self.config = config

    def _draw(self, cells: torch.Tensor, visible: torch.Tensor, wh: tuple[int, int]) -> torch.Tensor:
        """The configured target (:attr:`CodecConfig.target`) at each visible point: (N, P, H, W)."""
        if self.config.target == "blob":
            return _blobs(cells, visible, wh, self.config.blob_sigma)
        return _gaussians(cells, visible, wh, self.config.sigma)

    @property
    def stride(self) -> int:
        return self.config.stride

    def heatmap_wh(self, input_wh: tuple[int, int]) -> tuple[int, int]:
        """Heatmap size [W, H] for a model input [w, h] (the models crop their output to this)."""
        s = self.config.stride
        return math.ceil(input_wh[0] / s), math.ceil(input_wh[1] / s)

    def to_cells(self, points_px: Any) -> Any:
        """(..., 2) input pixels -> (..., 2) heatmap cells (numpy arrays or torch tensors)."""
        return (points_px + 0.5) / self.config.stride - 0.5

    def to_pixels(self, cells: Any) -> Any:
        """(..., 2) heatmap cells -> (..., 2) input pixels (numpy arrays or torch tensors)."""
        return (cells + 0.5) * self.config.stride - 0.5

    def _inside(self, points_px: torch.Tensor, input_wh: tuple[int, int]) -> torch.Tensor:
        import torch

        m = self.config.margin_px
        x, y = points_px[..., 0], points_px[..., 1]
        return (
            torch.isfinite(x)
            & torch.isfinite(y)
            & (x >= -0.5 - m)
            & (x <= input_wh[0] - 0.5 + m)
            & (y >= -0.5 - m)
            & (y <= input_wh[1] - 0.5 + m)
        )

    def _peaks(self, heatmaps: np.ndarray, search: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, C, H, W) float32 -> peak positions (N, C, 2) float32 input pixels and peak values (N, C).

        The arg-max is taken on ``search`` (default the maps), the refinement and the value on the maps.
        """
        ix, iy, value = argmax_2d(heatmaps if search is None else search)
        if search is not None:
            ix, iy, value = _hill_climb(heatmaps, ix, iy)
        if self.config.refine == "log_quadratic":
            x, y = refine_log_quadratic(heatmaps, ix, iy)
        else:
            x, y = ix.astype(np.float32), iy.astype(np.float32)
        cells = np.stack([x, y], axis=-1).astype(np.float32)
        return self.to_pixels(cells).astype(np.float32), value.astype(np.float32)


class KeypointCodec(_Codec):
    """Keypoints <-> K Gaussian maps plus a background channel (1 − max), as the paper's keypoint model.

    Encoded (:meth:`encode`):
        - ``heatmaps``: (N, K + 1, H, W) float32; channel K is the background.
        - ``weights``: (N, K + 1) float32 loss weight per channel: 0 for unknown points (not annotated, the
          model is not pushed either way), 1 for present and for known-absent points and the background.
        - ``visible``: (N, K) bool, the points drawn (known, finite and inside the image ± margin).
    """

    def __init__(self, config: CodecConfig | None = None, num_keypoints: int = NUM_KEYPOINTS):
        super().__init__(config or CodecConfig())
        self.num_keypoints = num_keypoints

    def encode(
        self,
        keypoints_px: np.ndarray | torch.Tensor,
        input_wh: tuple[int, int],
        known: np.ndarray | torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Targets for a batch.

        Args:
            keypoints_px: (N, K, 2) float input pixels, NaN = not in the image (absent) or not annotated.
            input_wh: model input size (w, h).
            known: (N, K) bool, False where a NaN point is unknown rather than absent; default all known.
        """
        import torch

        kp = _as_tensor(keypoints_px)
        if kp.ndim != 3 or kp.shape[1:] != (self.num_keypoints, 2):
            raise ValueError(f"keypoints_px must be (N, {self.num_keypoints}, 2), got {tuple(kp.shape)}")
        n = kp.shape[0]
        kn = torch.ones(n, self.num_keypoints, dtype=torch.bool) if known is None else torch.as_tensor(known)
        kn = kn.to(torch.bool)
        if kn.shape != kp.shape[:2]:
            raise ValueError(f"known must be {tuple(kp.shape[:2])}, got {tuple(kn.shape)}")
        visible = self._inside(kp, input_wh) & kn
        g = self._draw(self.to_cells(kp), visible, self.heatmap_wh(input_wh))
        background = 1.0 - (g * kn[..., None, None].float()).amax(dim=1, keepdim=True)
        weights = torch.cat([kn.float(), torch.ones(n, 1)], dim=1)
        return {"heatmaps": torch.cat([g, background], dim=1), "weights": weights, "visible": visible}

    def decode(self, heatmaps: Any) -> tuple[np.ndarray, np.ndarray]:
        """Peak per keypoint channel.

        Args:
            heatmaps: (N, K + 1, H, W) or (N, K, H, W) model output (probabilities; a numpy array or a torch
                tensor); the background is dropped.

        Returns:
            ``(keypoints_px, confidence)``: (N, K, 2) float32 input pixels and (N, K) float32 peak values.
        """
        maps = as_numpy(heatmaps)
        if maps.ndim != 4 or maps.shape[1] not in (self.num_keypoints, self.num_keypoints + 1):
            raise ValueError(f"heatmaps must be (N, {self.num_keypoints}[+1], H, W), got {tuple(maps.shape)}")
        return self._peaks(maps[:, : self.num_keypoints])  # a view: each image's K maps are contiguous


def _lines_and_known(
    lines_px: np.ndarray | torch.Tensor, known: np.ndarray | torch.Tensor | None, num_lines: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """A line codec's inputs checked: (N, L, 2, 2) float extremities and (N, L) bool known (default all)."""
    import torch

    ln = _as_tensor(lines_px)
    if ln.ndim != 4 or ln.shape[1:] != (num_lines, 2, 2):
        raise ValueError(f"lines_px must be (N, {num_lines}, 2, 2), got {tuple(ln.shape)}")
    kn = torch.ones(ln.shape[0], num_lines, dtype=torch.bool) if known is None else torch.as_tensor(known)
    return ln, kn.to(torch.bool)


class LineCodec(_Codec):
    """Line segments <-> one map per line with a peak (Gaussian or blob, :class:`CodecConfig`) at each visible
    extremity.

    Encoded (:meth:`encode`):
        - ``heatmaps``: (N, L, H, W) float32, max of the two extremity peaks.
        - ``presence``: (N, L) float32, 1 where the line is visible.
        - ``weights``: (N, L) float32, 0 for unknown lines.

    Decoded (:meth:`decode`): ``endpoints`` (N, L, 2, 2) px (ordered by x, then y), ``peak_scores``
    (N, L, 2), ``confidence`` (N, L) (sigmoid of the presence logit when given, else the weaker peak) and
    ``lines`` (N, L, 3) homogeneous lines ``a x + b y + c = 0`` through both endpoints with ``a² + b² = 1``.
    """

    def __init__(self, config: CodecConfig | None = None, num_lines: int = NUM_LINES):
        super().__init__(config or CodecConfig(stride=4, sigma=4.0))
        self.num_lines = num_lines

    def encode(
        self,
        lines_px: np.ndarray | torch.Tensor,
        input_wh: tuple[int, int],
        known: np.ndarray | torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Targets for a batch: ``lines_px`` (N, L, 2, 2) segment extremities in input pixels, NaN = absent."""
        import torch

        ln, kn = _lines_and_known(lines_px, known, self.num_lines)
        n = ln.shape[0]
        inside = self._inside(ln, input_wh) & kn[..., None]
        present = torch.isfinite(ln).all(dim=-1).all(dim=-1) & inside.any(dim=-1)
        wh = self.heatmap_wh(input_wh)
        g = self._draw(self.to_cells(ln.reshape(n, -1, 2)), inside.reshape(n, -1), wh)
        g = g.reshape(n, self.num_lines, 2, wh[1], wh[0]).amax(dim=2)
        return {"heatmaps": g, "presence": present.float(), "weights": kn.float()}

    def decode(self, heatmaps: Any, presence_logits: Any = None) -> dict[str, np.ndarray]:
        """First peak, suppression around it, second peak, both refined; then the line through them (numpy
        arrays or torch tensors in, float32 numpy arrays out)."""
        heat = as_numpy(heatmaps)
        if heat.ndim != 4 or heat.shape[1] != self.num_lines:
            raise ValueError(f"heatmaps must be (N, {self.num_lines}, H, W), got {tuple(heat.shape)}")
        heat = np.maximum(heat, np.float32(0.0))
        p1, s1 = self._peaks(heat)
        n, c, h, w = heat.shape
        c1 = self.to_cells(p1)
        ss = self.config.suppress_sigma
        xs = np.arange(w, dtype=np.float32)
        ys = np.arange(h, dtype=np.float32)
        d2 = (xs - c1[..., 0, None])[..., None, :] ** 2 + (ys - c1[..., 1, None])[..., :, None] ** 2
        search = heat * (1 - np.exp(-d2 / np.float32(2 * ss**2)))
        p2, s2 = self._peaks(heat, search=search.astype(np.float32))
        ends = np.stack([p1, p2], axis=2)  # (N, L, 2, 2)
        scores = np.stack([s1, s2], axis=-1)
        swap = (p2[..., 0] < p1[..., 0]) | ((p2[..., 0] == p1[..., 0]) & (p2[..., 1] < p1[..., 1]))
        ends = np.where(swap[..., None, None], ends[:, :, ::-1], ends)
        scores = np.where(swap[..., None], scores[..., ::-1], scores)
        ones = np.ones((n, c, 1), dtype=np.float32)
        line = np.cross(np.concatenate([ends[..., 0, :], ones], -1), np.concatenate([ends[..., 1, :], ones], -1))
        line = line / np.maximum(np.linalg.norm(line[..., :2], axis=-1, keepdims=True), 1e-12)
        conf = _sigmoid(as_numpy(presence_logits)) if presence_logits is not None else scores.min(axis=-1)
        return {"endpoints": ends, "peak_scores": scores, "confidence": conf, "lines": line.astype(np.float32)}


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return (1.0 / (1.0 + np.exp(-x))).astype(np.float32)


class LineRidgeCodec(_Codec):
    """Line segments <-> one map per line holding a Gaussian ridge (``sigma`` cells) along its visible part.

    A ridge needs no extremity to be seen: a head on features trained for keypoints learns "this marking passes
    here", and the decoder's weighted total-least-squares fit over the whole support is sub-cell accurate and
    extends to the line beyond the image (its intersections with other lines, outside the frame, come free).

    Encoded (:meth:`encode`): ``heatmaps`` (N, L, H, W) float32 ``exp(-d^2 / 2 sigma^2)`` of each cell's distance
    ``d`` (cells) to the segment, 0 for absent lines; ``presence`` (N, L); ``weights`` (N, L), 0 for unknown lines.

    Decoded (:meth:`decode`): ``endpoints`` (N, L, 2, 2) px, the extreme support cells projected on the fitted
    line (ordered by x, then y; NaN where no line), ``confidence`` (N, L) (the presence probability when given,
    else the support's mean value; 0 where no line), ``lines`` (N, L, 3) ``a x + b y + c = 0`` with
    ``a^2 + b^2 = 1`` and ``spread`` (N, L) the fitted cells' weighted RMS distance to the line (px).
    """

    def __init__(self, config: CodecConfig | None = None, num_lines: int = NUM_LINES):
        super().__init__(config or CodecConfig(stride=4, sigma=1.0, scheme="ridge"))
        self.num_lines = num_lines

    def encode(
        self,
        lines_px: np.ndarray | torch.Tensor,
        input_wh: tuple[int, int],
        known: np.ndarray | torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Targets for a batch: ``lines_px`` (N, L, 2, 2) visible-segment extremities in input pixels, NaN =
        absent."""
        import torch

        ln, kn = _lines_and_known(lines_px, known, self.num_lines)
        present = torch.isfinite(ln).all(dim=-1).all(dim=-1) & kn
        w, h = self.heatmap_wh(input_wh)
        cells = self.to_cells(torch.nan_to_num(ln))  # (N, L, 2, 2)
        a, b = cells[..., 0, :], cells[..., 1, :]
        gx = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w)
        gy = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1)
        ab = b - a
        length2 = (ab**2).sum(-1).clamp_min(1e-9)[..., None, None]
        t = (((gx - a[..., 0, None, None]) * ab[..., 0, None, None]) + ((gy - a[..., 1, None, None]) * ab[..., 1, None, None]))
        t = (t / length2).clamp(0.0, 1.0)
        dx = gx - (a[..., 0, None, None] + t * ab[..., 0, None, None])
        dy = gy - (a[..., 1, None, None] + t * ab[..., 1, None, None])
        heat = torch.exp(-(dx**2 + dy**2) / (2 * self.config.sigma**2)) * present[..., None, None].float()
        return {"heatmaps": heat, "presence": present.float(), "weights": kn.float()}

    def decode(self, heatmaps: Any, presence_logits: Any = None) -> dict[str, np.ndarray]:
        """Weighted total-least-squares line through each map's support (cells >= ``ridge_threshold`` and their
        neighbours within 2 cells, by value); numpy arrays or torch tensors in, float32 numpy arrays out."""
        from scipy.ndimage import maximum_filter

        heat = as_numpy(heatmaps)
        if heat.ndim != 4 or heat.shape[1] != self.num_lines:
            raise ValueError(f"heatmaps must be (N, {self.num_lines}, H, W), got {tuple(heat.shape)}")
        n, c, h, w = heat.shape
        support = heat >= self.config.ridge_threshold
        # the fit weighs every cell within 2 of the support by its value: the thresholded cells alone are a
        # truncated, sampled Gaussian whose centroid is biased by up to a fifth of a cell
        band = maximum_filter(support, size=(1, 1, 5, 5), mode="constant", cval=False)
        wts = np.where(band, np.maximum(heat, 0.0), 0.0).astype(np.float32)
        total = wts.sum(axis=(2, 3))
        count = support.sum(axis=(2, 3))
        # cell centres in input pixels (the codec's convention)
        xs = self.to_pixels(np.arange(w, dtype=np.float32)).reshape(1, 1, 1, w)
        ys = self.to_pixels(np.arange(h, dtype=np.float32)).reshape(1, 1, h, 1)
        safe = np.maximum(total, 1e-9)
        mx = (wts * xs).sum(axis=(2, 3)) / safe
        my = (wts * ys).sum(axis=(2, 3)) / safe
        ex, ey = xs - mx[..., None, None], ys - my[..., None, None]
        sxx = (wts * ex * ex).sum(axis=(2, 3)) / safe
        syy = (wts * ey * ey).sum(axis=(2, 3)) / safe
        sxy = (wts * ex * ey).sum(axis=(2, 3)) / safe
        # principal direction of the 2x2 scatter (closed form), the line's normal at right angles to it
        theta = 0.5 * np.arctan2(2 * sxy, sxx - syy)
        dx, dy = np.cos(theta), np.sin(theta)
        half = 0.5 * (sxx + syy)
        minor = np.maximum(half - np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy**2), 0.0)
        along = ex * dx[..., None, None] + ey * dy[..., None, None]
        t0 = np.where(support, along, np.inf).min(axis=(2, 3))
        t1 = np.where(support, along, -np.inf).max(axis=(2, 3))
        p0 = np.stack([mx + t0 * dx, my + t0 * dy], axis=-1)
        p1 = np.stack([mx + t1 * dx, my + t1 * dy], axis=-1)
        ends = np.stack([p0, p1], axis=2)
        swap = (p1[..., 0] < p0[..., 0]) | ((p1[..., 0] == p0[..., 0]) & (p1[..., 1] < p0[..., 1]))
        ends = np.where(swap[..., None, None], ends[:, :, ::-1], ends)
        nx, ny = -dy, dx
        line = np.stack([nx, ny, -(nx * mx + ny * my)], axis=-1)
        found = count >= self.config.min_cells
        support_mean = np.where(support, heat, 0.0).sum(axis=(2, 3)) / np.maximum(count, 1)
        conf = _sigmoid(as_numpy(presence_logits)) if presence_logits is not None else support_mean
        return {
            "endpoints": np.where(found[..., None, None], ends, np.nan).astype(np.float32),
            "confidence": np.where(found, conf, 0.0).astype(np.float32),
            "lines": np.where(found[..., None], line, np.nan).astype(np.float32),
            "spread": np.where(found, np.sqrt(minor), np.nan).astype(np.float32),
        }


def line_codec(config: CodecConfig) -> LineCodec | LineRidgeCodec:
    """The line codec of ``config.scheme``."""
    return LineRidgeCodec(config) if config.scheme == "ridge" else LineCodec(config)
