"""How a batch goes through the model in training and validation: precision, batching, targets and loss.

:class:`Runner` holds what both the training steps and validation need for one task (the codecs that encode
targets and decode outputs, the autocast setting, the loss of a stage), so the two cannot drift apart.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from pitchcal.models.heatmaps import CodecConfig, KeypointCodec, LineCodec
from pitchcal.train.config import TrainConfig
from pitchcal.train.losses import heatmap_loss, mse

__all__ = ["Runner", "amp_enabled", "collate"]


def amp_enabled(config: TrainConfig, device: torch.device) -> bool:
    """Whether the run uses bf16 autocast (``config.amp``; ``auto``: on CUDA and on CPUs with native bf16)."""
    if config.amp == "off":
        return False
    if config.amp == "bf16" or device.type == "cuda":
        return True
    return _cpu_has_native_bf16()


def _cpu_has_native_bf16() -> bool:
    """bf16 autocast pays on a CPU only with bf16 instructions (AVX512-BF16 or AMX); oneDNN also reports bf16
    "supported" on plain AVX-512, where it is emulated: measured 25% slower than fp32 on this project's CPU."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return " avx512_bf16" in flags or " amx_bf16" in flags


def collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack the samples' tensors into one batch, key by key."""
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


class Runner:
    """Forward + targets + loss for one task, shared by training and validation."""

    def __init__(self, config: TrainConfig, device: torch.device, amp: bool):
        self.config = config
        self.device = device
        self.amp = amp
        self.input_wh = tuple(config.data.input_wh)
        codec_cfg = config.resolved_codec
        self.codec: KeypointCodec | LineCodec = self._make_codec(codec_cfg)
        self._encoders: dict[str, KeypointCodec | LineCodec] = {codec_cfg.target: self.codec}

    def _make_codec(self, cfg: CodecConfig) -> KeypointCodec | LineCodec:
        return KeypointCodec(cfg) if self.config.task == "keypoints" else LineCodec(cfg)

    def encoder(self, target: str = "") -> KeypointCodec | LineCodec:
        """The codec that draws ``target`` (empty = the run's codec); decoding always uses :attr:`codec`."""
        if not target:
            return self.codec
        if target not in self._encoders:
            cfg = dataclasses.replace(self.config.resolved_codec, target=target)
            self._encoders[target] = self._make_codec(cfg)
        return self._encoders[target]

    def forward(self, model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> Any:
        x = batch["image"].to(self.device, non_blocking=True)
        if self.config.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            return model(x)

    def targets(self, batch: dict[str, torch.Tensor], target: str = "") -> dict[str, torch.Tensor]:
        """Encoded targets of a batch with the stage's ``target`` (empty = the run's codec)."""
        codec = self.encoder(target)
        if isinstance(codec, KeypointCodec):
            t = codec.encode(batch["keypoints"], self.input_wh, batch["keypoints_known"])
        else:
            t = codec.encode(batch["lines"], self.input_wh, batch["lines_known"])
        return {k: v.to(self.device) for k, v in t.items()}

    def loss(self, out: Any, targets: dict[str, torch.Tensor], loss_name: str) -> torch.Tensor:
        if isinstance(self.codec, KeypointCodec):
            return heatmap_loss(loss_name, out, targets["heatmaps"], targets["weights"])
        heat, presence = out
        loss = heatmap_loss(loss_name, heat, targets["heatmaps"], targets["weights"])
        bce = torch.nn.functional.binary_cross_entropy_with_logits(
            presence, targets["presence"], weight=targets["weights"]
        )
        return loss + self.config.presence_weight * bce

    def heat_mse(self, out: Any, targets: dict[str, torch.Tensor]) -> torch.Tensor:
        heat = out if isinstance(self.codec, KeypointCodec) else out[0]
        return mse(heat, targets["heatmaps"], targets["weights"])
