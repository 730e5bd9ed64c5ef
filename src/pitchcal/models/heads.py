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

__all__ = ["KeypointModel", "LineModel", "LineOutput", "ModelConfig", "build_model"]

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
    """

    task: str = "keypoints"
    backbone: str = "w18_small"
    head_channels: int = 0
    num_outputs: int = 57

    def __post_init__(self) -> None:
        if self.task not in ("keypoints", "lines"):
            raise ValueError(f"task must be 'keypoints' or 'lines', got {self.task!r}")

    @property
    def stride(self) -> int:
        return 2 if self.task == "keypoints" else 4

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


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


class KeypointModel(_Base):
    """The paper's keypoint model: all branches to 1/2 resolution + the stem's stride-2 features, 1x1 head.

    Input: (B, 3, H, W) float RGB in [0, 1].
    Output: (B, K + 1, ceil(H/2), ceil(W/2)) float, softmax over the channels; channel K is the background.
    """

    def __init__(self, config: ModelConfig):
        super().__init__(config)
        c_in = sum(self.backbone.branch_channels) + self.backbone.stem_channels
        self.hidden, self.out = _head(c_in, config.head_channels or c_in, config.num_outputs + 1)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        stem, ups, h, w = self._features(x, 2)
        y = self.out(self.hidden(torch.cat([ups, stem], dim=1)))
        return y[..., :h, :w]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.logits(x).float(), dim=1)


class LineOutput(NamedTuple):
    """``heatmaps`` (B, L, ceil(H/4), ceil(W/4)) in [0, 1], two peaks per line; ``presence_logits`` (B, L)."""

    heatmaps: torch.Tensor
    presence_logits: torch.Tensor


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
