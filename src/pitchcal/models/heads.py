"""The keypoint and line heatmap models: an HRNetV2 backbone plus a light head. ``nn.Module``s only.

Both models take (B, 3, H, W) float RGB in [0, 1] of any size: the input is normalised with the ImageNet
mean/std inside the model, padded at the bottom/right to a multiple of 32 and the output cropped back, so the
output has exactly ``ceil(H / stride) x ceil(W / stride)`` cells. They return raw heatmaps; decoding (cells to
pixels) belongs to :mod:`pitchcal.heatmaps`.
"""

from __future__ import annotations

import math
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

    def _features(self, x: torch.Tensor, stride: int) -> tuple[torch.Tensor, torch.Tensor, int, int]:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"expected (B, 3, H, W) RGB input, got {tuple(x.shape)}")
        x, h, w = _pad_to_stride((x - self.mean) / self.std)
        stem, branches = self.backbone(x)
        size = (x.shape[-2] // stride, x.shape[-1] // stride)
        ups = [F.interpolate(b, size=size, mode="bilinear", align_corners=True) for b in branches]
        return stem, torch.cat(ups, dim=1), math.ceil(h / stride), math.ceil(w / stride)


def _head(c_in: int, c_hidden: int, c_out: int) -> tuple[nn.Sequential, nn.Conv2d]:
    hidden = nn.Sequential(nn.Conv2d(c_in, c_hidden, 1), nn.BatchNorm2d(c_hidden), nn.ReLU(inplace=True))
    return hidden, nn.Conv2d(c_hidden, c_out, 1)


class LineOutput(NamedTuple):
    """``heatmaps`` (B, L, ceil(H/4), ceil(W/4)) in [0, 1]; ``presence_logits`` (B, L)."""

    heatmaps: torch.Tensor
    presence_logits: torch.Tensor


class LineHead(nn.Module):
    """Line ridges (:class:`pitchcal.heatmaps.LineRidgeCodec`) from a backbone's branches at 1/4 resolution:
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
        y: torch.Tensor | None = None
        for reduce, b in zip(self.reduce, branches, strict=True):
            r = reduce(b)
            if tuple(r.shape[-2:]) != size:
                r = F.interpolate(r, size=size, mode="bilinear", align_corners=True)
            y = r if y is None else y + r
        assert y is not None
        feat = self.features(y)[..., :h, :w]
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
        size = stem.shape[-2:]
        ups = [F.interpolate(b, size=size, mode="bilinear", align_corners=True) for b in branches]
        return self.out(self.hidden(torch.cat([*ups, stem], dim=1)))[..., :h, :w]

    def _backbone(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor], int, int]:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"expected (B, 3, H, W) RGB input, got {tuple(x.shape)}")
        xp, h, w = _pad_to_stride((x - self.mean) / self.std)
        stem, branches = self.backbone(xp)
        return stem, list(branches), h, w

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        stem, branches, h, w = self._backbone(x)
        return self._keypoint_logits(stem, branches, math.ceil(h / 2), math.ceil(w / 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.logits(x).float(), dim=1)

    def forward_with_lines(self, x: torch.Tensor) -> tuple[torch.Tensor, LineOutput]:
        """One backbone pass -> (keypoint probabilities as :meth:`forward`, the line head's :class:`LineOutput`)."""
        if self.line_head is None:
            raise ValueError("this keypoint model has no line head (config.line_head_channels = 0)")
        stem, branches, h, w = self._backbone(x)
        probs = torch.softmax(self._keypoint_logits(stem, branches, math.ceil(h / 2), math.ceil(w / 2)).float(), 1)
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
        _, ups, h, w = self._features(x, 4)
        feat = self.hidden(ups)[..., :h, :w]
        heat = torch.sigmoid(self.out(feat).float())
        pooled = torch.cat([feat.mean(dim=(2, 3)), feat.amax(dim=(2, 3))], dim=1)
        return LineOutput(heat, self.presence(pooled).float())


def build_model(config: ModelConfig) -> KeypointModel | LineModel:
    """The model for ``config.task``."""
    return KeypointModel(config) if config.task == "keypoints" else LineModel(config)
