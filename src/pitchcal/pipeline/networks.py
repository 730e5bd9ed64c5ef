"""The heatmap networks behind one numpy interface: ONNX Runtime (the default, no torch) or torch (``pitchcal[train]``).

A :class:`Network` takes a (B, 3, H, W) float32 RGB batch in [0, 1] and returns :class:`NetOutput` (numpy arrays):
keypoint maps and/or line maps with presence logits. :func:`open_network` picks the runtime and the file:

- an ``.onnx`` file runs on ONNX Runtime as it is (its pitchcal metadata gives the codec and input size);
- a ``.safetensors`` file runs on torch, or on ONNX Runtime through its export (the embedded default's export is
  shipped in ``pitchcal/data``; any other file is exported once into the user cache, which needs torch).
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Protocol

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["BACKENDS", "PRECISIONS", "ExportError", "NetOutput", "Network", "WeightsError", "default_weights", "open_network",
           "TALL_INPUT_WH", "is_embedded_default", "session_options", "shipped_onnx", "shipped_tall_onnx"]  # fmt: skip

BACKENDS = ("auto", "torch", "onnx")
PRECISIONS = ("auto", "fp32", "fp16", "int8")
META_KEY = "pitchcal"
TRAIN_EXTRA = "pip install 'pitchcal[train]'"


class WeightsError(RuntimeError):
    """A weights file is missing, unreadable or not a pitchcal model of the expected task."""


class ExportError(WeightsError):
    """A safetensors file could not be exported for ONNX Runtime (torch can still run it)."""


@dataclass
class NetOutput:
    """One model pass (numpy, float32): ``keypoints`` (B, 58, h, w) probabilities with the background channel,
    ``line_maps`` (B, 23, h', w') and ``presence`` (B, 23) logits; None where the network has no such output."""

    keypoints: np.ndarray | None = None
    line_maps: np.ndarray | None = None
    presence: np.ndarray | None = None


class Network(Protocol):
    task: str
    meta: dict[str, Any]

    def __call__(self, x: np.ndarray) -> NetOutput: ...


def default_weights(task: str = "keypoints") -> Path | None:
    """The embedded default weights for ``task`` (``keypoints`` or ``lines``), or None when not shipped."""
    p = _data_file(f"default_{task}.safetensors")
    return p if p.is_file() else None


def is_embedded_default(weights: Path, task: str = "keypoints") -> bool:
    """Whether ``weights`` is the embedded default's file for ``task`` (whose exports are shipped)."""
    default = default_weights(task)
    return default is not None and weights.resolve() == default.resolve()


def shipped_onnx(task: str = "keypoints", precision: str = "fp32") -> Path | None:
    """The ONNX export of the embedded default shipped in the package (``make models`` makes it), or None."""
    suffix = ".int8.onnx" if precision == "int8" else ".onnx"
    p = _data_file(f"default_{task}{suffix}")
    return p if p.is_file() else None


TALL_INPUT_WH = (192, 270)
"""The input of the embedded default's second export, for tall frames (portrait and phone crops): the trained
input's height and a width that holds a 2:3 frame at that height. A tall frame letterboxed into the trained
480x270 input fills 152 of its 480 columns (a 9:16 crop); the network's cost grows with the input's area, so the
other 328 columns cost twice the frame's own. Both exports are traced from the same weights
(:func:`pitchcal.models.onnx_backend.export_onnx`); :class:`pitchcal.pipeline.Detector` sends a frame here when it
fits at the trained scale (``bench/results/portrait.md``)."""


def shipped_tall_onnx() -> Path | None:
    """The embedded default's export at :data:`TALL_INPUT_WH` (fp32; ``make models`` makes it), or None."""
    p = _data_file("default_keypoints.tall.onnx")
    return p if p.is_file() else None


def _data_file(name: str) -> Path:
    return Path(str(resources.files("pitchcal") / "data" / name))


def torch_available() -> bool:
    try:
        import torch  # noqa: F401
    except ImportError:
        return False
    return True


def onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


# ------------------------------------------------------------------------------------------------ ONNX Runtime
def session_options(threads: int = 0) -> Any:
    """ONNX Runtime's session options for pitchcal's models (``threads`` intra-op threads, 0: all cores): every
    graph optimisation, and no busy-waiting of the pool threads between runs, because the pipelined batch run
    calibrates in another thread of this process meanwhile (in one process, 3 interleaved rounds of 48 frames on
    2 cores: 7.30 / 7.77 / 7.83 frames/s against 7.0 / 7.4 / 7.6 with spinning).

    No memory pattern: a pattern is planned and its block allocated for each input shape, and a folder run passes
    batches of several sizes (the flip test's mirrored passes take the images in doubt) two at a time, so the
    arena grew by blocks the kernel had to zero. Without it, 28 passes of batches of 1-4 in two threads made
    94,000 page faults and 0.22 s of system time against 150,000 and 0.37 s, all on the first passes, and the same
    time per pass after them (the same maps, bit for bit); a 96-frame ``pitchcal calibrate`` 165,000-183,000
    faults against 222,000-248,000 (five interleaved pairs)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    if threads > 0:
        opts.intra_op_num_threads = threads
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.enable_mem_pattern = False
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return opts


@dataclass
class OnnxNetwork:
    """An exported model on ONNX Runtime's CPU provider. ``threads`` 0: ONNX Runtime's default (all cores)."""

    path: Path
    threads: int = 0
    task: str = field(init=False)
    meta: dict[str, Any] = field(init=False)

    def __post_init__(self) -> None:
        import onnxruntime as ort

        try:
            self.session = ort.InferenceSession(str(self.path), session_options(self.threads),
                                                providers=["CPUExecutionProvider"])  # fmt: skip
        except Exception as e:  # noqa: BLE001 - onnxruntime raises its own exception types for a bad file
            raise WeightsError(f"cannot load ONNX model {self.path}: {type(e).__name__}: {e}") from None
        props = self.session.get_modelmeta().custom_metadata_map
        if META_KEY not in props:
            raise WeightsError(f"{self.path} is not a pitchcal ONNX export (no '{META_KEY}' metadata)")
        self.meta = json.loads(props[META_KEY])
        self.task = str(self.meta.get("model", {}).get("task", "keypoints"))
        self._names = [o.name for o in self.session.get_outputs()]

    def __call__(self, x: np.ndarray) -> NetOutput:
        out = dict(zip(self._names, self.session.run(None, {"image": np.ascontiguousarray(x, np.float32)}),
                       strict=True))  # fmt: skip
        if self.task == "lines":
            return NetOutput(None, out["heatmaps"], out.get("presence"))
        return NetOutput(out["heatmaps"], out.get("line_heatmaps"), out.get("presence"))

    def __getstate__(self) -> dict[str, Any]:  # a session does not pickle: a worker opens its own
        return {"path": self.path, "threads": self.threads}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.path, self.threads = state["path"], state["threads"]
        self.__post_init__()


# ------------------------------------------------------------------------------------------------ torch
class TorchNetwork:
    """A pitchcal weights file on torch (CPU or CUDA; ``precision`` fp16 runs under CUDA autocast)."""

    def __init__(self, path: Path, device: str = "cpu", precision: str = "fp32") -> None:
        from pitchcal.models.checkpoint import load_model

        try:
            model, _, meta = load_model(path, device)
        except Exception as e:  # noqa: BLE001 - a corrupt file can fail in safetensors, json or torch
            raise WeightsError(f"cannot load weights {path}: {type(e).__name__}: {e}") from None
        self.model, self.meta, self.path = model, meta, path
        self.task = str(model.config.task)
        self.device, self.precision = device, precision
        self.has_line_head = getattr(model, "line_head", None) is not None

    def __call__(self, x: np.ndarray) -> NetOutput:
        import contextlib

        import torch

        amp = (
            torch.autocast("cuda", dtype=torch.float16)
            if self.precision == "fp16" and str(self.device).startswith("cuda")
            else contextlib.nullcontext()
        )
        t = torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(self.device)
        with torch.inference_mode(), amp:
            if self.task == "lines":
                out = self.model(t)
                return NetOutput(None, _np(out.heatmaps), _np(out.presence_logits))
            if self.has_line_head:
                probs, lines = self.model.forward_with_lines(t)  # type: ignore[operator]
                return NetOutput(_np(probs), _np(lines.heatmaps), _np(lines.presence_logits))
            return NetOutput(_np(self.model(t)))


def _np(t: Any) -> np.ndarray | None:
    return None if t is None else t.detach().float().cpu().numpy()


# ------------------------------------------------------------------------------------------------ choosing
def resolve_backend(backend: str, device: str, weights: Path | None) -> str:
    """``auto`` -> onnx on the CPU (ONNX Runtime is a core dependency), torch on CUDA; an ``.onnx`` file is onnx."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    is_onnx_file = weights is not None and weights.suffix == ".onnx"
    if is_onnx_file:
        if backend == "torch":
            raise WeightsError(f"{weights} is an ONNX file: it runs on backend 'onnx' (or 'auto')")
        return "onnx"
    if backend == "torch" or device != "cpu":
        if backend == "onnx":
            log.warning("the ONNX backend runs on the CPU only; using torch on %s", device)
        return "torch"
    if onnxruntime_available():
        return "onnx"
    if backend == "onnx":
        raise WeightsError("backend 'onnx' needs onnxruntime: pip install onnxruntime")
    return "torch"


def open_network(
    weights: Path, task: str, backend: str, device: str = "cpu", precision: str = "fp32", threads: int = 0
) -> Network:
    """The network of a weights file on ``backend`` (already resolved: ``onnx`` or ``torch``).

    Raises:
        WeightsError: the file is missing or malformed, holds another task's model, or needs torch (a torch
            backend, an export) where torch is not installed: the message names the extra.
    """
    if not weights.is_file():
        raise WeightsError(f"{task} weights file not found: {weights}")
    net: Network
    if backend == "onnx":
        net = OnnxNetwork(_onnx_file(weights, task, precision), threads)
    else:
        if not torch_available():
            raise WeightsError(f"backend 'torch' needs torch, which is not installed: {TRAIN_EXTRA}")
        net = TorchNetwork(weights, device, precision)
    if net.task != task:
        raise WeightsError(f"{weights} holds a {net.task} model, expected {task}")
    return net


def _onnx_file(weights: Path, task: str, precision: str) -> Path:
    """The ONNX file that serves ``weights``: itself, the shipped export of the embedded default (int8 too), or a
    cached export (torch needed to make it)."""
    if weights.suffix == ".onnx":
        return weights
    if is_embedded_default(weights, task):
        shipped = shipped_onnx(task, precision)
        if shipped is not None:
            return shipped
        if precision == "int8":
            raise WeightsError("no int8 model is shipped in this installation: make models (or --precision fp32)")
    if precision == "int8":
        raise WeightsError("--precision int8 runs the shipped default model or an int8 .onnx file you give")
    if not torch_available():
        raise WeightsError(
            f"running {weights.name} on ONNX Runtime needs its export, made with torch ({TRAIN_EXTRA}); "
            "or export it elsewhere with `pitchcal export-onnx` and pass the .onnx file"
        )
    from pitchcal.models.onnx_backend import cached_onnx

    try:
        return cached_onnx(weights)
    except Exception as e:  # noqa: BLE001 - an export can fail in torch's tracer or onnx
        raise ExportError(f"cannot load weights {weights} (exporting them to ONNX): {type(e).__name__}: {e}") from None


def default_threads() -> int:
    """Intra-op threads of a model: ``PITCHCAL_THREADS`` when set, else the CPUs this process may use (what torch
    took before: ONNX Runtime's own default counts physical cores, which can be fewer in a container)."""
    env = os.environ.get("PITCHCAL_THREADS")
    if env:
        return max(1, int(env))
    from pitchcal.run import usable_cpus

    return usable_cpus()
