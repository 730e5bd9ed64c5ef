"""The keypoint and line heatmap models: an HRNetV2 backbone plus a light head. ``nn.Module``s only.

Both models take (B, 3, H, W) float RGB in [0, 1] of any size: the input is normalised with the ImageNet
mean/std inside the model, padded at the bottom/right to a multiple of 32 and the output cropped back, so the
output has exactly ``ceil(H / stride) x ceil(W / stride)`` cells. They return raw heatmaps; decoding (cells to
pixels) belongs to :mod:`pitchcal.models.heatmaps`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from pitchcal.models.efficientnet import EfficientNetLite0
from pitchcal.models.hrnet import STRIDE, HRNetBackbone, hrnet
from pitchcal.pitch import NUM_LINES

__all__ = ["KeypointModel", "LineHead", "LineModel", "LineOutput", "ModelConfig", "build_model", "line_head_grid"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """Which model to build.

    Attributes:
        task: ``"keypoints"`` (stride 2, 57 + background channels, softmax over channels) or ``"lines"``
            (stride 4, 23 channels, sigmoid, plus a presence logit per line).
        backbone: HRNet variant (``w18_small``, ``w18_small_v2``, ``w18``, ``w32``, ``w48``) or
            ``efficientnet_lite0`` (same heads on its stride 2/4/8/16/32 features).
        head_channels: width of the hidden 1x1 conv; 0 = the concatenated width, as the paper.
        num_outputs: 57 keypoints or 23 lines (the background channel is added for keypoints).
        line_head_channels: keypoints only: > 0 adds a :class:`LineHead` of this width on the same backbone
            (one forward pass gives keypoints and line ridges, :meth:`KeypointModel.forward_with_lines`).
    """

    task: str = "keypoints"
    backbone: str = "w18_small"
    head_channels: int = 0
    num_outputs: int = 57
    line_head_channels: int = 0

    def __post_init__(self) -> None:
        if self.task not in ("keypoints", "lines"):
            raise ValueError(f"task must be 'keypoints' or 'lines', got {self.task!r}")
        if self.line_head_channels and self.task != "keypoints":
            raise ValueError("line_head_channels is for a keypoint model (a line model is all line head)")

    @property
    def stride(self) -> int:
        return 2 if self.task == "keypoints" else 4

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def line_head_grid(input_hw: tuple[int, int]) -> tuple[tuple[int, int], int, int]:
    """For an (h, w) input: the padded 1/4 grid a :class:`LineHead` resizes the branches to, and the (h, w) cells
    it keeps (the input is padded to a multiple of the backbone's stride, as :class:`KeypointModel` does)."""
    h, w = input_hw
    ph, pw = math.ceil(h / STRIDE) * STRIDE, math.ceil(w / STRIDE) * STRIDE
    return (ph // 4, pw // 4), math.ceil(h / 4), math.ceil(w / 4)


def _pad_to_stride(x: torch.Tensor) -> tuple[torch.Tensor, int, int]:
    h, w = x.shape[-2:]
    ph, pw = (-h) % STRIDE, (-w) % STRIDE
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return x, h, w


class _Base(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.backbone: HRNetBackbone | EfficientNetLite0 = (
            EfficientNetLite0() if config.backbone == "efficientnet_lite0" else hrnet(config.backbone)
        )
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _backbone(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor], int, int]:
        """Normalised, padded input -> (stem, branches, h, w of the unpadded input)."""
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"expected (B, 3, H, W) RGB input, got {tuple(x.shape)}")
        xp, h, w = _pad_to_stride((x - self.mean) / self.std)
        stem, branches = self.backbone(xp)
        return stem, list(branches), h, w


@functools.lru_cache(maxsize=64)
def _interp_matrix_cached(n_in: int, n_out: int, device: str, dtype: torch.dtype) -> torch.Tensor:
    # a normal tensor even when first asked for under torch.inference_mode (a Calibrator's pass): the cache is
    # shared with training in the same process, where an inference tensor cannot be saved for backward
    with torch.inference_mode(False):
        scale = (n_in - 1) / (n_out - 1) if n_out > 1 else 0.0
        src = torch.arange(n_out, dtype=torch.float64) * scale
        hat = (1.0 - (src[:, None] - torch.arange(n_in, dtype=torch.float64)).abs()).clamp_(min=0.0)
        return hat.to(device=device, dtype=dtype)


def interp_matrix(n_in: int, n_out: int, like: torch.Tensor) -> torch.Tensor:
    """(n_out, n_in): 1-D linear interpolation with ``align_corners=True`` as a matrix, so that a bilinear
    upsampling of ``x`` (..., h, w) is ``A_h @ x @ A_w.T`` (the weights are the hat function of the distance to the
    source sample: exactly torch's ``interpolate`` weights). Cached per size, device and dtype: do not modify."""
    dtype = like.dtype if like.is_floating_point() else torch.float32
    return _interp_matrix_cached(n_in, n_out, str(like.device), dtype)


def conv1x1(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """A 1x1 convolution as one matrix product ((O, C) weights; BLAS beats the convolution kernels here)."""
    b, c, h, w = x.shape
    y = torch.matmul(weight, x.reshape(b, c, h * w))
    if bias is not None:
        y = y + bias[:, None]
    return y.view(b, -1, h, w)


def _reduce_first(c_in: int, c_out: int, hw_in: tuple[int, int], hw_keep: tuple[int, int]) -> bool:
    """Whether a (c_in, h, w) map costs fewer multiply-adds reduced to ``c_out`` channels before its upsampling
    to ``hw_keep`` (columns, then rows) than after it: the deep, wide branches are; a shallow branch with fewer
    channels than the head (HRNet's 16-channel stride-4 branch) is cheaper upsampled first."""
    (hi, wi), (kh, kw) = hw_in, hw_keep
    first = c_out * hi * wi * (c_in + kw) + c_out * kw * hi * kh
    after = c_in * hi * wi * kw + c_in * kw * hi * kh + c_out * c_in * kh * kw
    return first <= after


def _widen(x: torch.Tensor, width: int, keep: int) -> torch.Tensor:
    """``x`` (..., w) linearly interpolated to ``width`` columns (``align_corners=True``), the first ``keep``."""
    if x.shape[-1] == width:
        return x[..., :keep]
    return torch.matmul(x, interp_matrix(int(x.shape[-1]), width, x)[:keep].T)


def _cropped(x: torch.Tensor, kh: int, kw: int) -> torch.Tensor:
    """``x[..., :kh, :kw]`` without the slice of an axis it leaves whole: in an ONNX export each slice is a copy
    of the map (the stem's, 64 channels at half the input resolution)."""
    if x.shape[-2] > kh:
        x = x[..., :kh, :]
    return x[..., :kw] if x.shape[-1] > kw else x


def reduce_upsampled(
    features: Sequence[torch.Tensor],
    weight: torch.Tensor,
    size: tuple[int, int],
    keep: tuple[int, int] | None = None,
) -> torch.Tensor:
    """``conv1x1(cat([bilinear_up(f, size) for f in features]), weight)[..., :keep[0], :keep[1]]``
    (``align_corners=True``, no bias), computed without the upsampled concatenation.

    Interpolation is linear and per channel, so it commutes with the 1x1 convolution: each feature map is
    reduced by its columns of ``weight`` at its own resolution and widened to the kept columns, and one matrix
    product with the stacked row-interpolation matrices upsamples every branch's rows and sums them; a map with
    fewer channels than ``weight`` has rows is upsampled first and reduced with the full-size maps instead
    (:func:`_reduce_first`). Only the ``keep`` cells (default: all of ``size``) are computed: the rows of the
    interpolation matrices past them are dropped. The same numbers up to float rounding (about 1e-5 on the
    heatmap logits), at a fraction of the cost: the concatenation (304 channels at half the input resolution for
    HRNet-W18-small) is never made.
    """
    height, width = size
    kh, kw = keep if keep is not None else size
    parts = torch.split(weight, [f.shape[1] for f in features], dim=1)
    out: torch.Tensor | None = None
    rows: list[torch.Tensor] = []
    mats: list[torch.Tensor] = []
    for f, w in zip(features, parts, strict=True):
        hw_in = (int(f.shape[-2]), int(f.shape[-1]))
        if hw_in == (height, width):
            r = conv1x1(_cropped(f, kh, kw), w)
        elif _reduce_first(f.shape[1], w.shape[0], hw_in, (kh, kw)):
            r = _widen(conv1x1(f, w), width, kw)
            rows.append(r)
            mats.append(interp_matrix(hw_in[0], height, r)[:kh])
            continue
        else:
            up = _widen(f, width, kw)
            r = conv1x1(torch.matmul(interp_matrix(hw_in[0], height, up)[:kh], up), w)
        out = r if out is None else out + r
    if rows:
        up = torch.matmul(torch.cat(mats, dim=1), torch.cat(rows, dim=2))
        out = up if out is None else out + up
    assert out is not None, "no features"
    return out


def _head(c_in: int, c_hidden: int, c_out: int) -> tuple[nn.Sequential, nn.Conv2d]:
    hidden = nn.Sequential(nn.Conv2d(c_in, c_hidden, 1), nn.BatchNorm2d(c_hidden), nn.ReLU(inplace=True))
    return hidden, nn.Conv2d(c_hidden, c_out, 1)


def _hidden_of_upsampled(
    hidden: nn.Module, features: Sequence[torch.Tensor], size: tuple[int, int], keep: tuple[int, int]
) -> torch.Tensor:
    """``hidden`` (1x1 conv, BatchNorm, ReLU of :func:`_head`) applied to the upsampled concatenation of
    ``features``, by :func:`reduce_upsampled`, cropped to the ``keep`` cells. In eval mode the BatchNorm is an
    affine map folded into the convolution's weights (one pass over the full-resolution map fewer), and only the
    kept cells are computed; in training its batch statistics are those of the whole ``size`` map, as the model
    was trained."""
    conv, bn = hidden[0], hidden[1]
    weight, bias = conv.weight[:, :, 0, 0], conv.bias
    if bn.training or bn.running_var is None:
        feat = hidden[2](bn(reduce_upsampled(features, weight, size) + bias[:, None, None]))
        return feat[..., : keep[0], : keep[1]]
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
    bias = (bias - bn.running_mean) * scale + bn.bias
    return torch.relu(reduce_upsampled(features, weight * scale[:, None], size, keep) + bias[:, None, None])


def _channel_softmax(logits: torch.Tensor) -> torch.Tensor:
    """Softmax over the channels, in float32. In an ONNX export it is written out (max, exp, sum, divide):
    ONNX Runtime's ``Softmax`` on a non-last axis transposes internally and took 117 ms for one 480x270 frame's
    58 maps on this project's CPU, the written-out form a few ms."""
    x = logits.float()
    if not torch.onnx.is_in_onnx_export():
        return torch.softmax(x, dim=1)
    e = torch.exp(x - x.amax(dim=1, keepdim=True))
    return e / e.sum(dim=1, keepdim=True)


class LineOutput(NamedTuple):
    """``heatmaps`` (B, L, ceil(H/4), ceil(W/4)) in [0, 1]; ``presence_logits`` (B, L)."""

    heatmaps: torch.Tensor
    presence_logits: torch.Tensor


class LineHead(nn.Module):
    """Line ridges (:class:`pitchcal.models.heatmaps.LineRidgeCodec`) from a backbone's branches at 1/4 resolution:
    each branch reduced by a 1x1 convolution at its own resolution and the reductions upsampled and summed (the
    same as reducing the upsampled concatenation, at a fraction of the cost), then two 3x3 convolutions (a
    ridge is a local structure along the marking; the deep branches already say which marking it is) and a
    sigmoid map per line, plus a presence logit per line from the pooled features. Light enough to ride on the
    keypoint model's backbone (one pass for both) and to train on a CPU."""

    def __init__(self, branch_channels: tuple[int, ...] | list[int], channels: int, num_lines: int):
        super().__init__()
        c = channels
        self.reduce = nn.ModuleList(nn.Conv2d(ci, c, 1, bias=False) for ci in branch_channels)

        def block(k: int) -> list[nn.Module]:
            return [nn.Conv2d(c, c, k, padding=k // 2, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]

        self.features = nn.Sequential(nn.BatchNorm2d(c), nn.ReLU(inplace=True), *block(3), *block(3))
        self.out = nn.Conv2d(c, num_lines, 1)
        self.presence = nn.Linear(2 * c, num_lines)

    def logits(
        self, branches: list[torch.Tensor], size: tuple[int, int], h: int, w: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``branches`` of the padded input, ``size`` the padded 1/4 grid, ``(h, w)`` the cells to keep ->
        (ridge logits (B, L, h, w), presence logits (B, L))."""
        weight = torch.cat([r.weight[:, :, 0, 0] for r in self.reduce], dim=1)
        feat = self.features(reduce_upsampled(branches, weight, size))[..., :h, :w]
        pooled = torch.cat([feat.mean(dim=(2, 3)), feat.amax(dim=(2, 3))], dim=1)
        return self.out(feat), self.presence(pooled)

    def forward(self, branches: list[torch.Tensor], size: tuple[int, int], h: int, w: int) -> LineOutput:
        ridge, presence = self.logits(branches, size, h, w)
        return LineOutput(torch.sigmoid(ridge.float()), presence.float())


class KeypointModel(_Base):
    """The paper's keypoint model: all branches to 1/2 resolution + the stem's stride-2 features, 1x1 head;
    with ``config.line_head_channels`` also a :class:`LineHead` on the same backbone.

    Input: (B, 3, H, W) float RGB in [0, 1].
    Output: (B, K + 1, ceil(H/2), ceil(W/2)) float, softmax over the channels; channel K is the background.
    """

    def __init__(self, config: ModelConfig):
        super().__init__(config)
        c_in = sum(self.backbone.branch_channels) + self.backbone.stem_channels
        self.hidden, self.out = _head(c_in, config.head_channels or c_in, config.num_outputs + 1)
        self.line_head = (
            LineHead(self.backbone.branch_channels, config.line_head_channels, NUM_LINES)
            if config.line_head_channels
            else None
        )

    def _keypoint_logits(self, stem: torch.Tensor, branches: list[torch.Tensor], h: int, w: int) -> torch.Tensor:
        size = (int(stem.shape[-2]), int(stem.shape[-1]))
        feat = _hidden_of_upsampled(self.hidden, [*branches, stem], size, (h, w))
        return conv1x1(feat, self.out.weight[:, :, 0, 0], self.out.bias)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        stem, branches, h, w = self._backbone(x)
        return self._keypoint_logits(stem, branches, math.ceil(h / 2), math.ceil(w / 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _channel_softmax(self.logits(x))

    def forward_with_lines(self, x: torch.Tensor) -> tuple[torch.Tensor, LineOutput]:
        """One backbone pass -> (keypoint probabilities as :meth:`forward`, the line head's :class:`LineOutput`)."""
        if self.line_head is None:
            raise ValueError("this keypoint model has no line head (config.line_head_channels = 0)")
        stem, branches, h, w = self._backbone(x)
        probs = _channel_softmax(self._keypoint_logits(stem, branches, math.ceil(h / 2), math.ceil(w / 2)))
        return probs, self.line_head(branches, *line_head_grid((h, w)))

    def line_features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The backbone's branches of ``x`` (what the line head reads; cached to train it on a frozen backbone)."""
        return self._backbone(x)[1]


class LineModel(_Base):
    """Line model: all branches to 1/4 resolution, 1x1 head, a sigmoid heatmap per line (its two extremities)
    and a presence logit per line from globally pooled head features.

    Input: (B, 3, H, W) float RGB in [0, 1]. Output: :class:`LineOutput`.
    """

    def __init__(self, config: ModelConfig):
        super().__init__(config)
        c_in = sum(self.backbone.branch_channels)
        c_hidden = config.head_channels or c_in
        self.hidden, self.out = _head(c_in, c_hidden, config.num_outputs)
        self.presence = nn.Linear(2 * c_hidden, config.num_outputs)

    def forward(self, x: torch.Tensor) -> LineOutput:
        _, branches, h, w = self._backbone(x)
        size, hk, wk = line_head_grid((h, w))
        feat = _hidden_of_upsampled(self.hidden, branches, size, (hk, wk))
        heat = torch.sigmoid(self.out(feat).float())
        pooled = torch.cat([feat.mean(dim=(2, 3)), feat.amax(dim=(2, 3))], dim=1)
        return LineOutput(heat, self.presence(pooled).float())


def build_model(config: ModelConfig) -> KeypointModel | LineModel:
    """The model for ``config.task``."""
    return KeypointModel(config) if config.task == "keypoints" else LineModel(config)
