"""The heatmap models for ONNX Runtime: export from pitchcal weights (torch; :class:`pitchcal.pipeline.networks.
OnnxNetwork` runs the file without it).

On this project's 2-core CPU ONNX Runtime runs the keypoint network faster than eager torch with identical outputs
(``bench/onnx_speed.py``). An exported file carries the weights' pitchcal metadata (codec, input size, model
config) and the SHA-256 of the weights it came from, in the ONNX ``metadata_props`` key ``pitchcal``.
:func:`cached_onnx` exports a weights file once (per weights and model code) into the user cache
(``$XDG_CACHE_HOME/pitchcal/onnx``), so
``Calibrator(backend="onnx")`` needs no step by hand. Only the export needs torch; running needs onnxruntime.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import torch

__all__ = ["cached_onnx", "export_onnx", "onnx_available", "onnx_metadata"]

META_KEY = "pitchcal"
OPSET = 17


def onnx_available() -> bool:
    """Whether onnxruntime and onnx are importable (onnx comes with the ``pitchcal[train]`` extra)."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def export_onnx(
    weights: str | Path, out: str | Path, opset: int = OPSET, input_wh: tuple[int, int] | None = None
) -> Path:
    """Export a pitchcal weights file (keypoint or line model) to ONNX: dynamic batch, float32, metadata kept.

    The graph is traced at ``input_wh`` (default the weights' trained input size), the only size it serves (the
Calibrator runs torch at any other); the file's metadata records that size. The file is written atomically.
Raises ValueError for a file without pitchcal metadata."""
    import onnx

    from pitchcal.models.checkpoint import load_model

    src, dst = Path(weights), Path(out)
    model, _, meta = load_model(src, "cpu")
    wh = input_wh or meta.get("input_wh") or (480, 270)
    if input_wh is not None:
        meta = {**meta, "input_wh": [int(input_wh[0]), int(input_wh[1])]}
    x = torch.zeros(1, 3, int(wh[1]), int(wh[0]))
    names = ["heatmaps"] if model.config.task == "keypoints" else ["heatmaps", "presence"]
    graph: torch.nn.Module = model
    if getattr(model, "line_head", None) is not None:
        graph, names = _WithLines(model), ["heatmaps", "line_heatmaps", "presence"]
    dyn = {n: {0: "batch"} for n in ["image", *names]}
    dst.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=dst.parent) as tmp:
        raw = Path(tmp) / "raw.onnx"
        with torch.inference_mode(), warnings.catch_warnings():
            # the crop to the input's own size is traced as constants: an export serves its trained input size
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            torch.onnx.export(
                graph, (x,), str(raw), input_names=["image"], output_names=names, dynamic_axes=dyn,
                opset_version=opset, dynamo=False,
            )  # fmt: skip
        proto = onnx.load(str(raw))
        entry = proto.metadata_props.add()
        entry.key = META_KEY
        entry.value = json.dumps({**meta, "weights_sha256": _sha256(src), "outputs": names})
        tmp_out = Path(tmp) / "out.onnx"
        onnx.save(proto, str(tmp_out))
        tmp_out.replace(dst)
    return dst


class _WithLines(torch.nn.Module):
    """A keypoint model with a line head as one graph of three outputs (keypoint maps, line maps, presence)."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        probs, lines = self.model.forward_with_lines(x)  # type: ignore[operator]
        return probs, lines.heatmaps, lines.presence_logits


def onnx_metadata(path: str | Path) -> dict[str, Any]:
    """The pitchcal metadata of an exported file (``{}`` when it has none)."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    props = sess.get_modelmeta().custom_metadata_map
    return json.loads(props[META_KEY]) if META_KEY in props else {}


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pitchcal" / "onnx"


def _graph_code_digest() -> str:
    """SHA-256 of the code an export traces (this package's model modules): a cached export is remade when the
    graph code changes, not only when the weights do (a faster head must not be shadowed by a stale export)."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def cached_onnx(weights: str | Path) -> Path:
    """The ONNX export of a weights file, made once per file content and model code into :func:`cache_dir`."""
    src = Path(weights)
    key = hashlib.sha256(f"{_sha256(src)}:{_graph_code_digest()}:{OPSET}".encode()).hexdigest()
    dst = cache_dir() / f"{key[:20]}.onnx"
    if not dst.is_file():
        export_onnx(src, dst)
    return dst
