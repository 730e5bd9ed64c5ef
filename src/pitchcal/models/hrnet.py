"""HRNetV2 backbone (Wang et al. 2019), written here with timm's parameter names and shapes.

Every parameter and buffer up to the last stage (``conv1``, ``bn1``, ``conv2``, ``bn2``, ``layer1``,
``transition1..3``, ``stage2..4``) has the name and shape of timm's ``hrnet_w*`` checkpoints, so ImageNet weights
downloaded elsewhere load with :func:`load_backbone_weights`; timm's classification heads (``incre_modules``,
``downsamp_modules``, ``final_layer``, ``classifier``) are not built.

The backbone returns the four branch outputs at strides 4, 8, 16, 32 plus the stem's stride-2 features (after
``conv1``/``bn1``/ReLU), which the keypoint head uses as a high-resolution skip. Inputs must be multiples of 32;
the heads pad and crop (:mod:`pitchcal.models.heads`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

logger = logging.getLogger(__name__)

__all__ = [
    "HRNET_VARIANTS",
    "HRNetBackbone",
    "HRNetConfig",
    "HRNetStageConfig",
    "hrnet",
    "load_backbone_weights",
]

BN_MOMENTUM = 0.1
STRIDE = 32
"""Inputs to the backbone must be multiples of this (stride of the lowest-resolution branch)."""


@dataclass(frozen=True)
class HRNetStageConfig:
    """One HRNet stage: ``num_modules`` high-resolution modules of ``num_blocks[b]`` blocks per branch."""

    num_modules: int
    num_blocks: tuple[int, ...]
    num_channels: tuple[int, ...]
    bottleneck: bool = False


@dataclass(frozen=True)
class HRNetConfig:
    """A backbone variant, as timm's ``cfg_cls``."""

    stem_width: int
    stage1: HRNetStageConfig
    stage2: HRNetStageConfig
    stage3: HRNetStageConfig
    stage4: HRNetStageConfig


def _variant(
    l1_blocks: int, l1_ch: int, width: int, blocks: int, modules: tuple[int, int, int]
) -> HRNetConfig:
    w = (width, 2 * width, 4 * width, 8 * width)
    return HRNetConfig(
        stem_width=64,
        stage1=HRNetStageConfig(1, (l1_blocks,), (l1_ch,), bottleneck=True),
        stage2=HRNetStageConfig(modules[0], (blocks,) * 2, w[:2]),
        stage3=HRNetStageConfig(modules[1], (blocks,) * 3, w[:3]),
        stage4=HRNetStageConfig(modules[2], (blocks,) * 4, w),
    )


HRNET_VARIANTS: dict[str, HRNetConfig] = {
    "w18_small": _variant(1, 32, 16, 2, (1, 1, 1)),
    "w18_small_v2": _variant(2, 64, 18, 2, (1, 3, 2)),
    "w18": _variant(4, 64, 18, 4, (1, 4, 3)),
    "w32": _variant(4, 64, 32, 4, (1, 4, 3)),
    "w48": _variant(4, 64, 48, 4, (1, 4, 3)),
}
"""The timm variants by short name (timm's model name is ``"hrnet_" + name``)."""


def _bn(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c, momentum=BN_MOMENTUM)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = _bn(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = _bn(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + shortcut)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = _bn(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)
        self.bn2 = _bn(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = _bn(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return self.relu(y + shortcut)


def _make_blocks(block: type[BasicBlock | Bottleneck], inplanes: int, planes: int, n: int) -> nn.Sequential:
    downsample = None
    if inplanes != planes * block.expansion:
        downsample = nn.Sequential(
            nn.Conv2d(inplanes, planes * block.expansion, 1, bias=False), _bn(planes * block.expansion)
        )
    layers: list[nn.Module] = [block(inplanes, planes, 1, downsample)]
    layers += [block(planes * block.expansion, planes) for _ in range(n - 1)]
    return nn.Sequential(*layers)


class HighResolutionModule(nn.Module):
    """Parallel branches, then every branch fused into every output resolution (sum, ReLU)."""

    def __init__(self, in_channels: Sequence[int], num_blocks: Sequence[int], num_channels: Sequence[int]):
        super().__init__()
        n = len(num_channels)
        self.branches = nn.ModuleList(
            _make_blocks(BasicBlock, in_channels[b], num_channels[b], num_blocks[b]) for b in range(n)
        )
        ch = list(num_channels)
        fuse: list[nn.ModuleList] = []
        for i in range(n):
            row: list[nn.Module] = []
            for j in range(n):
                if j > i:
                    row.append(
                        nn.Sequential(
                            nn.Conv2d(ch[j], ch[i], 1, bias=False),
                            _bn(ch[i]),
                            nn.Upsample(scale_factor=2 ** (j - i), mode="nearest"),
                        )
                    )
                elif j == i:
                    row.append(nn.Identity())
                else:
                    downs: list[nn.Module] = []
                    for k in range(i - j):
                        if k == i - j - 1:
                            downs.append(
                                nn.Sequential(nn.Conv2d(ch[j], ch[i], 3, 2, 1, bias=False), _bn(ch[i]))
                            )
                        else:
                            downs.append(
                                nn.Sequential(
                                    nn.Conv2d(ch[j], ch[j], 3, 2, 1, bias=False),
                                    _bn(ch[j]),
                                    nn.ReLU(inplace=False),
                                )
                            )
                    row.append(nn.Sequential(*downs))
            fuse.append(nn.ModuleList(row))
        self.fuse_layers = nn.ModuleList(fuse) if n > 1 else nn.ModuleList()
        self.fuse_act = nn.ReLU(inplace=False)

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        xs = [branch(x) for branch, x in zip(self.branches, xs, strict=True)]
        if not len(self.fuse_layers):
            return xs
        out = []
        for row in self.fuse_layers:
            y = row[0](xs[0])
            for j in range(1, len(xs)):
                y = y + row[j](xs[j])
            out.append(self.fuse_act(y))
        return out


def _transition(pre: Sequence[int], cur: Sequence[int]) -> nn.ModuleList:
    layers: list[nn.Module] = []
    for i, c in enumerate(cur):
        if i < len(pre):
            if c != pre[i]:
                layers.append(nn.Sequential(nn.Conv2d(pre[i], c, 3, 1, 1, bias=False), _bn(c), nn.ReLU()))
            else:
                layers.append(nn.Identity())
        else:
            downs = []
            for j in range(i + 1 - len(pre)):
                out = c if j == i - len(pre) else pre[-1]
                downs.append(nn.Sequential(nn.Conv2d(pre[-1], out, 3, 2, 1, bias=False), _bn(out), nn.ReLU()))
            layers.append(nn.Sequential(*downs))
    return nn.ModuleList(layers)


class HRNetBackbone(nn.Module):
    """HRNetV2 feature extractor.

    Input: (B, 3, H, W) float, H and W multiples of :data:`STRIDE`.
    Output: ``(stem, branches)``: stem (B, stem_width, H/2, W/2) and 4 tensors (B, C_b, H/2^(b+2), W/2^(b+2)).
    """

    def __init__(self, config: HRNetConfig):
        super().__init__()
        self.config = config
        sw = config.stem_width
        self.conv1 = nn.Conv2d(3, sw, 3, 2, 1, bias=False)
        self.bn1 = _bn(sw)
        self.conv2 = nn.Conv2d(sw, 64, 3, 2, 1, bias=False)
        self.bn2 = _bn(64)
        self.relu = nn.ReLU(inplace=True)
        s1 = config.stage1
        self.layer1 = _make_blocks(Bottleneck, 64, s1.num_channels[0], s1.num_blocks[0])
        pre = [s1.num_channels[0] * Bottleneck.expansion]
        for k, stage in ((1, config.stage2), (2, config.stage3), (3, config.stage4)):
            setattr(self, f"transition{k}", _transition(pre, stage.num_channels))
            modules = []
            in_ch = list(stage.num_channels)
            for _ in range(stage.num_modules):
                modules.append(HighResolutionModule(in_ch, stage.num_blocks, stage.num_channels))
            setattr(self, f"stage{k + 1}", nn.Sequential(*modules))
            pre = list(stage.num_channels)
        self.branch_channels: tuple[int, ...] = tuple(config.stage4.num_channels)
        self.stem_channels = sw

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        stem = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(stem)))
        xs = [self.layer1(y)]
        for k in (1, 2, 3):
            transition: nn.ModuleList = getattr(self, f"transition{k}")
            # a new branch is made from the last (lowest-resolution) branch of the previous stage
            xs = [t(xs[min(i, len(xs) - 1)]) for i, t in enumerate(transition)]
            for module in getattr(self, f"stage{k + 1}"):
                xs = module(xs)
        return stem, xs


def hrnet(variant: str) -> HRNetBackbone:
    """Build a backbone by short name (``w18_small``, ``w18_small_v2``, ``w18``, ``w32``, ``w48``)."""
    name = variant.removeprefix("hrnet_")
    if name not in HRNET_VARIANTS:
        raise ValueError(f"unknown HRNet variant {variant!r}; expected one of {sorted(HRNET_VARIANTS)}")
    return HRNetBackbone(HRNET_VARIANTS[name])


def load_backbone_weights(
    backbone: HRNetBackbone, path: str | Path | Mapping[str, torch.Tensor]
) -> list[str]:
    """Load timm ImageNet weights (``.safetensors``, ``.pth``/``.bin`` or a state dict) into ``backbone``.

    Keys of timm's classification heads are ignored; any backbone key that is missing or has the wrong shape is
    an error (the file is for another variant).

    Returns:
        The ignored (head) keys of the file.
    """
    if isinstance(path, Mapping):
        state = dict(path)
    else:
        p = Path(path)
        if p.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(p))
        else:
            state = torch.load(str(p), map_location="cpu", weights_only=True)
            if "state_dict" in state and isinstance(state["state_dict"], Mapping):
                state = state["state_dict"]
    state = {k.removeprefix("module.").removeprefix("backbone."): v for k, v in state.items()}
    own = backbone.state_dict()
    ignored = [k for k in state if k not in own]
    missing = [k for k in own if k not in state]
    wrong = [k for k in own if k in state and tuple(state[k].shape) != tuple(own[k].shape)]
    if missing or wrong:
        raise ValueError(
            f"backbone weights do not match: {len(missing)} missing (e.g. {missing[:3]}), "
            f"{len(wrong)} with another shape (e.g. {wrong[:3]})"
        )
    backbone.load_state_dict({k: state[k] for k in own}, strict=True)
    logger.info("loaded %d backbone tensors, ignored %d head tensors", len(own), len(ignored))
    return ignored
