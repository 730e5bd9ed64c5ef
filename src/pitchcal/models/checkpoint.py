"""Model weights as safetensors with their configs embedded (metadata key ``pitchcal``, a JSON object).

The metadata holds ``model`` (:class:`~pitchcal.models.heads.ModelConfig` fields), ``codec``
(:class:`~pitchcal.models.heatmaps.CodecConfig` fields), ``input_wh`` (the training input size) and, for training
checkpoints, the resolved training ``config`` and the ``epoch``/``val`` figures.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from pitchcal._io import FILE_MODE, atomic_path
from pitchcal.models.heads import KeypointModel, LineModel, ModelConfig, build_model
from pitchcal.models.heatmaps import CodecConfig

__all__ = ["export_half", "load_model", "read_metadata", "save_weights"]

META_KEY = "pitchcal"


def _atomic_save(tensors: Mapping[str, torch.Tensor], path: Path, metadata: dict[str, str]) -> None:
    from safetensors.torch import save_file

    with atomic_path(path) as tmp:
        save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp), metadata=metadata)
        os.chmod(tmp, FILE_MODE)  # safetensors writes a file of its own (0600) in the temp's place


def save_weights(
    path: str | Path, model: torch.nn.Module, meta: Mapping[str, Any], dtype: torch.dtype | None = None
) -> None:
    """Write ``model``'s state dict (optionally cast floats to ``dtype``) with ``meta`` embedded, atomically."""
    state = model.state_dict()
    if dtype is not None:
        state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
    _atomic_save(state, Path(path), {META_KEY: json.dumps(dict(meta))})


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The embedded ``pitchcal`` metadata of a weights file (``{}`` if it has none)."""
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
    return json.loads(meta[META_KEY]) if META_KEY in meta else {}


def load_model(
    path: str | Path, device: str | torch.device = "cpu"
) -> tuple[KeypointModel | LineModel, CodecConfig, dict[str, Any]]:
    """Build the model a weights file describes and load it (float32, eval mode).

    Returns:
        ``(model, codec_config, metadata)``; ``metadata["input_wh"]`` is the input size it was trained at.

    Raises:
        FileNotFoundError: no such file. ValueError: the file has no pitchcal metadata or does not match.
    """
    from safetensors.torch import load_file

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"weights file {p} does not exist")
    meta = read_metadata(p)
    if "model" not in meta or "codec" not in meta:
        raise ValueError(f"{p} has no pitchcal model metadata")
    model = build_model(ModelConfig(**meta["model"]))
    state = {k: v.float() if v.is_floating_point() else v for k, v in load_file(str(p)).items()}
    model.load_state_dict(state, strict=True)
    return model.to(device).eval(), CodecConfig(**meta["codec"]), meta


def export_half(src: str | Path, dst: str | Path) -> int:
    """Copy a weights file as float16 (metadata kept, training-only fields dropped). Returns the bytes written."""
    from safetensors.torch import load_file

    meta = read_metadata(src)
    meta.pop("optimizer", None)
    state = {k: v.half() if v.is_floating_point() else v for k, v in load_file(str(src)).items()}
    _atomic_save(state, Path(dst), {META_KEY: json.dumps(meta)})
    return Path(dst).stat().st_size
