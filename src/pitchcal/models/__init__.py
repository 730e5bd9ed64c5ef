"""Heatmap models: the HRNetV2 backbone, the keypoint and line heads, weights files with configs (torch), and the
heatmap codecs (:mod:`pitchcal.models.heatmaps`: numpy decoding for inference, torch encoding for training).

The names load from their module on first use, so the torch-free inference that imports
:mod:`pitchcal.models.heatmaps` does not import torch through this package.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pitchcal._lazy import attach

if TYPE_CHECKING:
    from pitchcal.models.checkpoint import export_half, load_model, read_metadata, save_weights
    from pitchcal.models.heads import KeypointModel, LineModel, LineOutput, ModelConfig, build_model
    from pitchcal.models.heatmaps import CodecConfig, KeypointCodec, LineCodec, LineRidgeCodec, line_codec
    from pitchcal.models.hrnet import HRNET_VARIANTS, HRNetBackbone, load_backbone_weights

_WHERE = {
    "export_half": ".checkpoint",
    "load_model": ".checkpoint",
    "read_metadata": ".checkpoint",
    "save_weights": ".checkpoint",
    "KeypointModel": ".heads",
    "LineModel": ".heads",
    "LineOutput": ".heads",
    "ModelConfig": ".heads",
    "build_model": ".heads",
    "CodecConfig": ".heatmaps",
    "KeypointCodec": ".heatmaps",
    "LineCodec": ".heatmaps",
    "LineRidgeCodec": ".heatmaps",
    "line_codec": ".heatmaps",
    "HRNET_VARIANTS": ".hrnet",
    "HRNetBackbone": ".hrnet",
    "load_backbone_weights": ".hrnet",
}
"""Names loaded from their module on first use (the torch modules import torch then; the codecs do not). The
``hrnet`` builder is ``pitchcal.models.hrnet.hrnet``: a lazy name would clash with its submodule."""

__getattr__, __dir__ = attach(__name__, _WHERE)

__all__ = [
    "HRNET_VARIANTS",
    "CodecConfig",
    "HRNetBackbone",
    "KeypointCodec",
    "KeypointModel",
    "LineCodec",
    "LineModel",
    "LineOutput",
    "LineRidgeCodec",
    "ModelConfig",
    "build_model",
    "export_half",
    "line_codec",
    "load_backbone_weights",
    "load_model",
    "read_metadata",
    "save_weights",
]
