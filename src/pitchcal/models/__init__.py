"""Heatmap models (torch): the HRNetV2 backbone, the keypoint and line heads, weights files with configs."""

from __future__ import annotations

from pitchcal.models.checkpoint import export_half, load_model, read_metadata, save_weights
from pitchcal.models.heads import KeypointModel, LineModel, LineOutput, ModelConfig, build_model
from pitchcal.models.hrnet import HRNET_VARIANTS, HRNetBackbone, hrnet, load_backbone_weights

__all__ = [
    "HRNET_VARIANTS",
    "HRNetBackbone",
    "KeypointModel",
    "LineModel",
    "LineOutput",
    "ModelConfig",
    "build_model",
    "export_half",
    "hrnet",
    "load_backbone_weights",
    "load_model",
    "read_metadata",
    "save_weights",
]
