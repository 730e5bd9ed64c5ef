"""Image -> camera: the keypoint (and optional line) model, the codec's decoding and the calibration engine.

:class:`Calibrator` loads safetensors weights (default: the embedded model in ``pitchcal/data``), runs the
models on one image or a batch (numpy arrays in BGR or RGB, or file paths; any resolution), decodes the
heatmaps with the codec stored in the weights' metadata, and calibrates each image with
:func:`pitchcal.calibrate.calibrate` (iterative voter + line intersections + refinement by default).

Pixel frames: the model sees the image resized to its training input size; decoded points are mapped to a
*calibration frame* of width 960 with the image's aspect ratio (the solver's pixel thresholds are tuned for
960 x 540), and the camera found there is rescaled to the input image's own pixels. Every returned camera,
keypoint and line is in the input image's pixels.

Data problems (an unreadable file, a 1x1 image, a grey frame with no pitch) are results with a ``reason``,
never exceptions; a missing or malformed weights file raises :class:`WeightsError` when the Calibrator is built.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, overload

import cv2
import numpy as np
import torch

from pitchcal.calibrate import CalibrationResult, SolverConfig, calibrate
from pitchcal.camera import Camera
from pitchcal.heatmaps import CodecConfig, KeypointCodec, LineCodec, LineRidgeCodec, line_codec, resize_points
from pitchcal.image_evidence import (
    ImageJudge,
    calibration_size,
    confidence_features,
    image_confidence,
    to_calibration_frame,
)
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_KEYPOINTS, SOCCERNET_PITCH, Marking

log = logging.getLogger(__name__)

__all__ = ["Calibrator", "ImageResult", "WeightsError", "default_weights", "load_image"]

MIN_IMAGE_SIDE = 16
"""Images smaller than this (either side) cannot show a pitch the model could read: IMAGE_TOO_SMALL."""

ImageInput = np.ndarray | str | Path

DETECTOR_SOLVER = SolverConfig(
    ransac_threshold_px=10.0,
    refine_inlier_px=10.0,
    refine_keypoint_groups=("line-line", "line-conic", "tangent"),
)
"""The engine's settings for heatmap detections: their gross errors and spread (median ~4 px at 960 x 540 for
the embedded model) are larger than annotators' clicks, so the homography filter and the refinement's inlier
gate are wider than the paper's 5 px; the 13 "extra" points (centre and penalty marks, circle quarter points:
no visible intersection marks them) seed the solver but stay out of the final refinement. Measured on 200
synthetic frames of a validation seed (2000003), default model with flip test: Score 0.732 -> 0.749."""

_FLIP_KEYPOINTS = torch.from_numpy(SOCCERNET_PITCH.keypoint_permutation(-1.0, 1.0))
_ROTATE_KEYPOINTS = torch.from_numpy(SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0))
_FLIP_LINES = torch.from_numpy(SOCCERNET_PITCH.line_permutation(-1.0, 1.0))
_FLIP_ROTATE_KEYPOINTS = _FLIP_KEYPOINTS[_ROTATE_KEYPOINTS]  # label j of the rotated relabelling of a mirror
_FLIP_ALL = torch.cat([_FLIP_KEYPOINTS, torch.tensor([NUM_KEYPOINTS])])  # the background channel stays
_FLIP_ROTATE_ALL = torch.cat([_FLIP_ROTATE_KEYPOINTS, torch.tensor([NUM_KEYPOINTS])])


class WeightsError(RuntimeError):
    """A weights file is missing, unreadable or not a pitchcal model of the expected task."""


def default_weights(task: str = "keypoints") -> Path | None:
    """The embedded default weights for ``task`` (``keypoints`` or ``lines``), or None when not shipped."""
    ref = resources.files("pitchcal") / "data" / f"default_{task}.safetensors"
    p = Path(str(ref))
    return p if p.is_file() else None


@dataclass
class ImageResult:
    """The outcome for one image.

    Attributes:
        id: the caller's id (file stem for paths, else the batch position as a string).
        camera: the camera in the input image's pixels, or None (then ``reason`` says why).
        confidence: in [0, 1]: with ``refine_image`` the calibrated probability that the camera is right (every
            labelled point within 10 px on held-out real clips), else the calibration engine's score; 0 without a
            camera (``LOW_CONFIDENCE`` results keep theirs).
        keypoints: (57, 3) float64 x, y (input pixels) and peak confidence of the detected keypoints (NaN below
            the detection threshold), or None when the image could not be read.
        inliers: (57,) bool, the keypoints the final camera explains.
        lines: straight marking -> (2, 2) segment extremities (input pixels) of the lines given to the solver.
        reason: None, a :class:`pitchcal.calibrate.FailReason` name, or ``UNREADABLE_IMAGE`` /
            ``IMAGE_TOO_SMALL`` / ``INVALID_INPUT`` with a detail after a colon.
        image_wh: (W, H) of the input image (None when unreadable).
        calibration: the engine's full result (rmse, algorithm, timings, diagnostics), None before it ran.
        timings: seconds: ``model`` (this image's share of the batch), ``calibrate``, ``refine_image``.
        image_refinement: the marking-pixel refinement's outcome (``accepted``, ``reason``, ``matches`` and the
            alignment ``before`` / ``after``: share of projected marking samples on a marking, share of marking
            pixels explained), None when it did not run.
    """

    id: str
    camera: Camera | None
    confidence: float = 0.0
    keypoints: np.ndarray | None = None
    inliers: np.ndarray | None = None
    lines: dict[Marking, np.ndarray] = field(default_factory=dict)
    reason: str | None = None
    image_wh: tuple[int, int] | None = None
    calibration: CalibrationResult | None = None
    timings: dict[str, float] = field(default_factory=dict)
    image_refinement: dict[str, Any] | None = None

    def __bool__(self) -> bool:
        return self.camera is not None

    @property
    def keypoints_used(self) -> np.ndarray | None:
        """(57, 3) the detected keypoints the camera explains (NaN elsewhere), None without keypoints."""
        if self.keypoints is None:
            return None
        kp = self.keypoints.copy()
        if self.inliers is not None and self.inliers.any():
            kp[~self.inliers] = np.nan
        return kp


def load_image(item: ImageInput, color_order: str = "bgr") -> np.ndarray:
    """A path or an array -> (H, W, 3) uint8 BGR. Raises ``ValueError`` with the reason when impossible."""
    if isinstance(item, (str, Path)):
        p = Path(item)
        if not p.is_file():
            raise ValueError(f"no such file: {p}")
        data = np.fromfile(str(p), dtype=np.uint8)
        try:
            img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        except cv2.error as e:  # e.g. a header claiming more pixels than OpenCV decodes (CV_IO_MAX_IMAGE_PIXELS)
            raise ValueError(f"not an image OpenCV can decode: {p.name} ({' '.join(str(e).split())[-80:]})") from None
        if img is None:
            raise ValueError(f"not an image OpenCV can decode: {p.name}")
        return img
    img = np.asarray(item)
    if img.ndim == 2:
        img = cv2.cvtColor(img.astype(np.uint8) if img.dtype != np.uint8 else img, cv2.COLOR_GRAY2BGR)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"expected an (H, W, 3) image array, got shape {img.shape}")
    if img.shape[2] == 4:
        img = img[:, :, :3]
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and np.nanmax(img, initial=0.0) <= 1.0:
            img = img * 255.0
        img = np.clip(np.nan_to_num(img), 0, 255).astype(np.uint8)
    if color_order.lower() == "rgb":
        img = img[:, :, ::-1]
    elif color_order.lower() != "bgr":
        raise ValueError(f"color_order must be 'bgr' or 'rgb', got {color_order!r}")
    return np.ascontiguousarray(img)


def _load(path: Path | None, task: str, device: str) -> tuple[Any, Any, tuple[int, int], dict[str, Any]] | None:
    from pitchcal.models.checkpoint import load_model

    if path is None:
        return None
    p = Path(path)
    if not p.is_file():
        raise WeightsError(f"{task} weights file not found: {p}")
    try:
        model, codec_cfg, meta = load_model(p, device)
    except Exception as e:  # noqa: BLE001 - a corrupt file can fail in safetensors, json or torch
        raise WeightsError(f"cannot load {task} weights {p}: {type(e).__name__}: {e}") from None
    if model.config.task != task:
        raise WeightsError(f"{p} holds a {model.config.task} model, expected {task}")
    wh = meta.get("input_wh") or (480, 270)
    return model, codec_cfg, (int(wh[0]), int(wh[1])), meta


BACKENDS = ("auto", "torch", "onnx")


def _resolve_backend(backend: str, device: torch.device) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "torch" or device.type != "cpu":
        if backend == "onnx":
            log.warning("the ONNX backend runs on the CPU only; using torch on %s", device)
        return "torch"
    from pitchcal.models.onnx_backend import onnx_available

    if onnx_available():
        return "onnx"
    if backend == "onnx":
        raise WeightsError("backend 'onnx' needs onnxruntime and onnx: pip install 'pitchcal[onnx]'")
    return "torch"


class Calibrator:
    """Single images or batches -> cameras.

    Args:
        weights_keypoints: keypoint model safetensors; None = the embedded default (``pitchcal/data``).
        weights_lines: a separate line model's safetensors; None = the keypoint model's own line head when it
            has one (one backbone pass for both: the embedded default does), else the embedded default lines
            model when shipped (pass ``use_lines=False`` to run without lines).
        device: ``cpu`` or ``cuda`` (``cuda`` falls back to cpu with a warning when unavailable).
        solver: the calibration engine's settings.
        input_wh: model input size; default the size the model was trained at (from its metadata).
        min_keypoint_confidence: decoded keypoints with a lower peak are dropped (the solver's iterative voter
            then works down from 0.5 to 0.2).
        min_line_confidence: lines with a lower presence are not given to the solver.
        use_lines: run the line model (or head) when one is available; False is the keypoint-only path exactly.
        lines_below: with ``refine_image``, the detected lines are a second opinion: where the keypoint camera's
            image confidence is below this (or there is none), the engine also runs with the lines and the
            camera the image scores higher is kept (1.0: every frame; 0.0: only frames the keypoints give no
            camera). Lines of a few pixels' error would otherwise pull cameras the keypoints got right. Without
            ``refine_image`` (no image to judge) the lines are used only where the keypoints give no camera.
        flip_test: also run the models on the mirrored image and average the heatmaps, relabelled left <->
            right (test-time augmentation as in mmpose's ``flip_test``): twice the model time, measured
            +0.02 Score and lower keypoint L2 on held-out synthetic frames.
        refine_image: refine each camera against the image's own marking pixels
            (:func:`pitchcal.image_evidence.refine_with_image`), kept only when the alignment improves, the
            keypoints still agree and no marking jumps to a neighbouring line. The result's ``confidence`` is
            then the image confidence (:func:`pitchcal.image_evidence.image_confidence`: the probability that
            the camera is right, from its alignment with the markings and the keypoints' agreement); without it,
            the engine's. The same score judges the engine's candidate cameras where the keypoints cannot tell
            them apart (:class:`pitchcal.image_evidence.ImageJudge`: symmetric label splits, rescue starts).
        min_confidence: cameras with a lower confidence are not returned (reason ``LOW_CONFIDENCE``).
        backend: ``torch``, ``onnx`` (ONNX Runtime's CPU provider on an export made once per weights file into the
            user cache; outputs equal to torch's within 1e-5) or ``auto``: onnx on the CPU when the
            ``pitchcal[onnx]`` extra is installed (measured faster here, ``bench/onnx_speed.py``), else torch.
        batch_size: at most this many images per model pass (a larger :meth:`calibrate_batch` goes through the
            model in slices of it; None: the whole batch at once). 32-128 suits a GPU.
        precision: ``fp32``, ``fp16`` (torch autocast on CUDA; ignored with a warning on the CPU) or ``auto``:
            fp16 on CUDA, fp32 on the CPU. The heatmaps are decoded in fp32 either way.

    Raises:
        WeightsError: a weights file is missing or malformed (also when no default model is shipped).
    """

    def __init__(
        self,
        weights_keypoints: str | Path | None = None,
        weights_lines: str | Path | None = None,
        device: str = "cpu",
        solver: SolverConfig | None = None,
        input_wh: tuple[int, int] | None = None,
        min_keypoint_confidence: float = 0.1,
        min_line_confidence: float = 0.5,
        use_lines: bool = True,
        lines_below: float = 0.9,
        flip_test: bool = True,
        refine_image: bool = True,
        min_confidence: float = 0.0,
        backend: str = "auto",
        batch_size: int | None = None,
        precision: str = "auto",
    ) -> None:
        if device.startswith("cuda") and not torch.cuda.is_available():
            log.warning("CUDA is not available; running on the CPU")
            device = "cpu"
        self.device = torch.device(device)
        if batch_size is not None and int(batch_size) < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        self.batch_size = int(batch_size) if batch_size is not None else None
        if precision not in ("auto", "fp32", "fp16"):
            raise ValueError(f"precision must be 'auto', 'fp32' or 'fp16', got {precision!r}")
        if precision == "fp16" and self.device.type != "cuda":
            log.warning("fp16 runs on CUDA only; running fp32 on %s", self.device)
        self.precision = "fp16" if precision != "fp32" and self.device.type == "cuda" else "fp32"
        self._model_lock = threading.Lock()  # one model pass at a time when pipelined batches share a Calibrator
        self.solver = solver or DETECTOR_SOLVER
        self.flip_test = bool(flip_test)
        self.refine_image = bool(refine_image)
        self.min_confidence = float(min_confidence)
        self.min_keypoint_confidence = float(min_keypoint_confidence)
        self.min_line_confidence = float(min_line_confidence)
        self.use_lines = bool(use_lines)
        self.lines_below = float(lines_below)
        kp_path = Path(weights_keypoints) if weights_keypoints is not None else default_weights("keypoints")
        if kp_path is None:
            raise WeightsError("no keypoint weights given and no embedded default model is shipped")
        loaded = _load(kp_path, "keypoints", device)
        assert loaded is not None
        self.keypoint_model, kcfg, kwh, kmeta = loaded
        self.keypoint_codec = KeypointCodec(kcfg)
        self.input_wh: tuple[int, int] = (int(input_wh[0]), int(input_wh[1])) if input_wh is not None else kwh
        self.weights_keypoints = kp_path
        # lines: a separate line model when one is given, else the keypoint model's own head, else the default
        self.shared_lines = (
            use_lines and weights_lines is None and getattr(self.keypoint_model, "line_head", None) is not None
        )
        ln_path = None
        if use_lines and not self.shared_lines:
            ln_path = Path(weights_lines) if weights_lines is not None else default_weights("lines")
        self.weights_lines = ln_path
        lined = _load(ln_path, "lines", device) if ln_path is not None else None
        self.line_model = lined[0] if lined is not None else None
        self.line_codec: LineCodec | LineRidgeCodec | None = line_codec(lined[1]) if lined is not None else None
        self.line_input_wh: tuple[int, int] | None = None
        if lined is not None:
            self.line_input_wh = self.input_wh if input_wh is not None else lined[2]
        if self.shared_lines:
            self.line_codec = line_codec(CodecConfig(**kmeta["line_codec"]))
            self.line_input_wh = self.input_wh
        self.backend = _resolve_backend(backend, self.device)
        if self.backend == "onnx" and (self.input_wh != kwh or (lined is not None and self.line_input_wh != lined[2])):
            log.warning("the ONNX export is made at the trained input size; running torch at %s", self.input_wh)
            self.backend = "torch"
        if self.backend == "onnx":
            self._load_onnx(kp_path, ln_path)

    def _load_onnx(self, kp_path: Path, ln_path: Path | None) -> None:
        """The loaded models' ONNX exports (made once per weights file), as many threads as torch has; on any
        failure the torch models stay and the backend is torch (an export problem never stops a run)."""
        from pitchcal.models.onnx_backend import OnnxModel, cached_onnx

        threads = torch.get_num_threads()
        try:
            kp_model = OnnxModel(cached_onnx(kp_path), threads)
            ln_model = self.line_model
            if ln_model is not None and ln_path is not None:
                ln_model = OnnxModel(cached_onnx(ln_path), threads)
        except Exception as e:  # noqa: BLE001 - an export/runtime failure falls back, never stops a run
            log.warning("ONNX backend unavailable (%s: %s); running torch", type(e).__name__, e)
            self.backend = "torch"
            return
        self.keypoint_model, self.line_model = kp_model, ln_model

    # ------------------------------------------------------------------------------------------ running
    def calibrate(self, image: ImageInput, color_order: str = "bgr", id: str | None = None) -> ImageResult:
        """One image (array or path) -> :class:`ImageResult`."""
        return self.calibrate_batch([image], color_order, [id] if id is not None else None)[0]

    def calibrate_many(
        self,
        images: Iterable[ImageInput],
        batch: int = 4,
        color_order: str = "bgr",
        ids: Iterable[str] | None = None,
    ) -> Iterator[ImageResult]:
        """A stream of images (arrays and/or paths; a generator is read lazily, a few batches ahead) -> one
        :class:`ImageResult` each, in order, with two batches of ``batch`` images in flight: one batch's decoding
        and model pass overlap the other's calibration (:func:`pitchcal.run.ordered_map`), as ``pitchcal
        calibrate`` runs. The results are those of :meth:`calibrate_batch` on each batch.

        Args:
            ids: one per image (default: a path's stem, else the image's index in the stream); a different count
                raises ``ValueError``.
        """
        from pitchcal.run import batched, ordered_map, pipeline_threads

        named = zip(images, ids, strict=True) if ids is not None else ((im, _default_id(im, i)) for i, im in enumerate(images))

        def run(chunk: list[tuple[ImageInput, str]]) -> list[ImageResult]:
            return self.calibrate_batch([im for im, _ in chunk], color_order, [n for _, n in chunk])

        for results in ordered_map(run, batched(named, batch), pipeline_threads(1, batch)):
            yield from results

    @overload
    def __call__(self, images: ImageInput, color_order: str = "bgr") -> ImageResult: ...

    @overload
    def __call__(
        self, images: list[ImageInput] | tuple[ImageInput, ...], color_order: str = "bgr"
    ) -> list[ImageResult]: ...

    def __call__(
        self, images: ImageInput | list[ImageInput] | tuple[ImageInput, ...], color_order: str = "bgr"
    ) -> ImageResult | list[ImageResult]:
        """``cal(image)`` -> one :class:`ImageResult`; ``cal([image, ...])`` -> a list of them, in order.

        An image is an (H, W, 3) array or a file path; a list or tuple is a batch (run through the model
        together, :meth:`calibrate_batch`). A stack of arrays (an (N, H, W, 3) array) is a batch too.
        """
        if isinstance(images, (list, tuple)):
            return self.calibrate_batch(list(images), color_order)
        if isinstance(images, np.ndarray) and images.ndim == 4:
            return self.calibrate_batch(list(images), color_order)
        return self.calibrate(images, color_order)

    def calibrate_batch(
        self,
        images: Sequence[ImageInput],
        color_order: str = "bgr",
        ids: Sequence[str] | None = None,
        solve_pool: Any = None,
    ) -> list[ImageResult]:
        """A batch of images (arrays and/or paths, any sizes) -> one :class:`ImageResult` each, in order.

        Unreadable or too small images get a result with a reason; the others go through the model together
        (in slices of ``batch_size``). ``solve_pool`` (a :class:`pitchcal.run.SolvePool`) runs the per-image
        calibration in worker processes, with the same results; several threads may call this method on one
        Calibrator at once (the model passes take turns), which is how :mod:`pitchcal.run` pipelines batches.
        """
        n = len(images)
        names = list(ids) if ids is not None else [_default_id(im, i) for i, im in enumerate(images)]
        if len(names) != n:
            raise ValueError(f"got {n} images and {len(names)} ids")
        out: list[ImageResult | None] = [None] * n
        good: list[int] = []
        imgs: list[np.ndarray] = []
        for i, item in enumerate(images):
            img = _usable_image(item, color_order, names[i])
            if isinstance(img, ImageResult):
                out[i] = img
                continue
            good.append(i)
            imgs.append(img)
        if imgs:
            t0 = time.perf_counter()
            _LOCK_WAIT.seconds = 0.0
            kps, lines = self._detect(imgs)
            t_model = (time.perf_counter() - t0 - _LOCK_WAIT.seconds) / len(imgs)  # not the other batch's turn
            calls = [(names[i], imgs[k], kps[k], lines[k] if lines is not None else None) for k, i in enumerate(good)]
            solved = solve_pool.solve(calls) if solve_pool is not None else [self._solve(*c) for c in calls]
            for i, res in zip(good, solved, strict=True):
                res.timings["model"] = t_model
                out[i] = res
        return [r for r in out if r is not None]

    def _tensor(self, imgs: Sequence[np.ndarray], wh: tuple[int, int]) -> torch.Tensor:
        batch = np.stack(
            [cv2.cvtColor(cv2.resize(im, wh, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB) for im in imgs]
        )
        return torch.from_numpy(batch).to(self.device).permute(0, 3, 1, 2).float().div_(255.0)

    @torch.inference_mode()
    def _detect(self, imgs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """Models + decoding: ((B, 57, 3) x, y, conf in model-input pixels of each model, (B, 23, 2, 3) or None).

        Points are returned in *input image* pixels (mapped back from the model input with the resize rule).
        More than ``batch_size`` images go through the models in slices of ``batch_size``.
        """
        step = self.batch_size or max(1, len(imgs))
        if len(imgs) > step:
            parts = [self._detect(imgs[k : k + step]) for k in range(0, len(imgs), step)]
            kp_all = np.concatenate([p[0] for p in parts])
            ln_parts = [p[1] for p in parts if p[1] is not None]
            return kp_all, np.concatenate(ln_parts) if ln_parts else None
        wh = self.input_wh
        x = self._tensor(imgs, wh)  # resizing (cv2, GIL released) overlaps another thread's model pass
        has_lines = self.line_model is not None and self.line_codec is not None and self.line_input_wh is not None
        lx = self._tensor(imgs, self.line_input_wh) if has_lines and self.line_input_wh is not None else None
        line_out: tuple[torch.Tensor, torch.Tensor | None] | None
        amp = (
            torch.autocast("cuda", dtype=torch.float16)
            if self.precision == "fp16" and self.backend == "torch"
            else contextlib.nullcontext()
        )
        t_wait = time.perf_counter()
        with self._model_lock, amp:
            _LOCK_WAIT.seconds = getattr(_LOCK_WAIT, "seconds", 0.0) + time.perf_counter() - t_wait
            if self.shared_lines:
                heat, line_out = self._forward_shared(x)
            else:
                heat = self._forward_keypoints(x).float()
                line_out = self._forward_lines(lx) if lx is not None else None
        pts, conf = self.keypoint_codec.decode(heat)
        pts_np, conf_np = pts.cpu().numpy().astype(np.float64), conf.cpu().numpy().astype(np.float64)
        kps = np.empty((len(imgs), NUM_KEYPOINTS, 3))
        for b, im in enumerate(imgs):
            src = (im.shape[1], im.shape[0])
            kps[b, :, :2] = resize_points(pts_np[b], wh, src)
            kps[b, :, 2] = conf_np[b]
        if line_out is None or self.line_codec is None or self.line_input_wh is None:
            return kps, None
        lwh = self.line_input_wh
        line_heat, presence = line_out[0].float(), line_out[1].float() if line_out[1] is not None else None
        dec = self.line_codec.decode(line_heat, presence)
        ends = dec["endpoints"].cpu().numpy().astype(np.float64)
        lconf = dec["confidence"].cpu().numpy().astype(np.float64)
        lines = np.empty((len(imgs), len(LINE_MODEL_CLASSES), 2, 3))
        for b, im in enumerate(imgs):
            src = (im.shape[1], im.shape[0])
            lines[b, :, :, :2] = resize_points(ends[b].reshape(-1, 2), lwh, src).reshape(-1, 2, 2)
            lines[b, :, :, 2] = lconf[b][:, None]
        return kps, lines

    def _forward_keypoints(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, 58, h, w) probabilities, averaged with the mirrored image's when ``flip_test``.

        The mirrored prediction is flipped back and relabelled left <-> right; when the image's labels follow
        the 180° remap (views along the long axis), the relabelling that agrees better with the direct
        prediction is used, so the two never split one point between the two labels.
        """
        if not self.flip_test:
            return self.keypoint_model(x)
        return self._merge_keypoint_flip(self.keypoint_model(torch.cat([x, x.flip(-1)])), len(x))

    @staticmethod
    def _merge_keypoint_flip(both: torch.Tensor, n: int) -> torch.Tensor:
        """The direct (first ``n``) and mirrored (last ``n``) keypoint maps -> their average, relabelled.

        Which relabelling (left <-> right, or the 180° remap on top) agrees better with the direct maps is read
        from one Gram matrix per image (every direct map against every mirrored one), so the maps are permuted
        once, by the chosen relabelling, instead of building both candidates."""
        k = NUM_KEYPOINTS
        direct, back = both[:n], both[n:].flip(-1)
        flat_d, flat_b = direct[:, :k].reshape(n, k, -1), back[:, :k].reshape(n, k, -1)
        gram = torch.matmul(flat_d, flat_b.transpose(1, 2))  # (n, k, k): <direct i, mirrored j>
        rows = torch.arange(k)
        agree_f = gram[:, rows, _FLIP_KEYPOINTS].sum(dim=1)
        agree_r = gram[:, rows, _FLIP_ROTATE_KEYPOINTS].sum(dim=1)
        perms = torch.where((agree_r > agree_f).cpu()[:, None], _FLIP_ROTATE_ALL, _FLIP_ALL)  # (n, k + 1)
        merged = torch.empty_like(direct)
        for b in range(n):  # the chosen relabelling, written in place (no per-image copies to stack)
            torch.index_select(back[b], 0, perms[b], out=merged[b])
        return merged.add_(direct).mul_(0.5)

    def _forward_lines(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(B, 3, H, W) -> line heatmaps (B, 23, h, w) and presence logits, flip-averaged like the keypoints."""
        assert self.line_model is not None
        if not self.flip_test:
            out = self.line_model(x)
            return out.heatmaps, out.presence_logits
        return self._merge_line_flip(self.line_model(torch.cat([x, x.flip(-1)])), len(x))

    @staticmethod
    def _merge_line_flip(out: Any, n: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The direct (first ``n``) and mirrored (last ``n``) line outputs -> their average, relabelled."""
        heat = 0.5 * (out.heatmaps[:n] + out.heatmaps[n:].flip(-1)[:, _FLIP_LINES])
        pres = out.presence_logits
        if pres is not None:
            pres = 0.5 * (pres[:n] + pres[n:][:, _FLIP_LINES])
        return heat, pres

    def _forward_shared(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor | None]]:
        """One pass of a keypoint model with a line head -> (keypoint maps as :meth:`_forward_keypoints`, line
        ridge maps and presence logits as :meth:`_forward_lines`)."""
        if not self.flip_test:
            probs, out = self.keypoint_model.forward_with_lines(x)
            return probs.float(), (out.heatmaps, out.presence_logits)
        n = len(x)
        probs, out = self.keypoint_model.forward_with_lines(torch.cat([x, x.flip(-1)]))
        return self._merge_keypoint_flip(probs, n).float(), self._merge_line_flip(out, n)

    def calibrate_keypoints(
        self,
        image: ImageInput,
        keypoints: np.ndarray,
        color_order: str = "bgr",
        id: str = "0",
        lines: np.ndarray | None = None,
    ) -> ImageResult:
        """An image and keypoints (and lines) detected elsewhere (another detector, or a cached model pass: an
        earlier result's ``keypoints``) -> :class:`ImageResult`: no model runs; the same thresholds, engine,
        image refinement and confidence as :meth:`calibrate`.

        Args:
            keypoints: (57, 3) x, y in the image's pixels and confidence (NaN x, y = not detected).
            lines: (23, 2, 3) two points on each line of :data:`pitchcal.pitch.LINE_MODEL_CLASSES` (x, y in the
                image's pixels, and the line's confidence in both rows; NaN = not detected), or None.
        """
        kp = np.asarray(keypoints, dtype=np.float64)
        if kp.shape != (NUM_KEYPOINTS, 3):
            raise ValueError(f"keypoints must have shape ({NUM_KEYPOINTS}, 3), got {kp.shape}")
        ln = None if lines is None else np.asarray(lines, dtype=np.float64)
        if ln is not None and ln.shape != (len(LINE_MODEL_CLASSES), 2, 3):
            raise ValueError(f"lines must have shape ({len(LINE_MODEL_CLASSES)}, 2, 3), got {ln.shape}")
        img = _usable_image(image, color_order, id)
        return img if isinstance(img, ImageResult) else self._solve(id, img, kp, ln)

    def _solve(self, id: str, img: np.ndarray, kp: np.ndarray, lines: np.ndarray | None) -> ImageResult:
        """Threshold, map to the calibration frame, calibrate, and bring the camera back to the image's pixels."""
        h, w = img.shape[:2]
        src = (w, h)
        calib_wh = calibration_size(src)
        kp = kp.copy()
        kp[kp[:, 2] < self.min_keypoint_confidence] = np.nan
        kp_c = kp.copy()
        kp_c[:, :2] = resize_points(kp[:, :2], src, calib_wh)
        line_obs: dict[Marking, np.ndarray] = {}
        used_lines: dict[Marking, np.ndarray] = {}
        if lines is not None:
            for j, m in enumerate(LINE_MODEL_CLASSES):
                seg = lines[j]
                if seg[0, 2] >= self.min_line_confidence and np.all(np.isfinite(seg[:, :2])):
                    if np.linalg.norm(seg[0, :2] - seg[1, :2]) < 4.0:
                        continue  # a collapsed segment gives no direction
                    used_lines[m] = seg[:, :2].copy()
                    line_obs[m] = resize_points(seg[:, :2], src, calib_wh)
        t0 = time.perf_counter()
        # the image is resized here; its marking evidence is made when the engine first asks the judge
        judge = ImageJudge(kp_c, to_calibration_frame(img)) if self.refine_image else None
        t_resize = time.perf_counter() - t0
        try:
            res, confidence, with_lines = self._calibrate_judged(kp_c, line_obs, calib_wh, judge)
        except Exception as e:  # noqa: BLE001 - the per-image boundary: a solver bug must not stop a batch
            log.exception("calibration of %s failed", id)
            return ImageResult(
                id, None, 0.0, kp, None, used_lines, f"UNEXPECTED: {type(e).__name__}: {e}", src
            )
        if not with_lines:
            used_lines = {}
        t_cal = time.perf_counter() - t0 - t_resize - (judge.seconds if judge is not None else 0.0)
        refinement = None
        if judge is not None and res.camera is not None:
            outcome = judge.refine(res.camera)
            refinement = outcome.to_dict()
            refinement["engine_confidence"] = round(float(res.confidence), 4)
            refinement["judged_candidates"] = judge.calls
            if line_obs:
                refinement["lines_used"] = with_lines
            if outcome.accepted:
                res = replace(res, camera=outcome.camera)
        t_img = t_resize + judge.seconds if judge is not None else 0.0
        low = res.camera is not None and confidence < self.min_confidence
        cam = res.camera.rescaled(src, from_wh=calib_wh) if res.camera is not None and not low else None
        if low:
            reason: str | None = f"LOW_CONFIDENCE: {confidence:.3f} < {self.min_confidence:g}"
        elif cam is None:
            reason = res.reason.name if res.reason is not None else "UNEXPECTED"
        else:
            reason = None
        return ImageResult(
            id=id,
            camera=cam,
            confidence=float(confidence) if cam is not None or low else 0.0,
            keypoints=kp,
            inliers=np.asarray(res.inliers, dtype=bool),
            lines=used_lines,
            reason=reason,
            image_wh=src,
            calibration=res,
            timings={"calibrate": t_cal, "refine_image": t_img},
            image_refinement=refinement,
        )


    def _calibrate_judged(
        self,
        kp: np.ndarray,
        line_obs: dict[Marking, np.ndarray],
        calib_wh: tuple[int, int],
        judge: ImageJudge | None,
    ) -> tuple[CalibrationResult, float, bool]:
        """The engine on the keypoints, and with the lines too where the image doubts that camera (module
        docstring of :class:`Calibrator`, ``lines_below``) -> (result, its confidence, whether lines made it)."""

        def scored(r: CalibrationResult) -> float:
            if r.camera is None:
                return -1.0
            if judge is None:
                return float(r.confidence)
            return image_confidence(confidence_features(judge.refine(r.camera).features, r.confidence))

        res = calibrate(kp, None, None, calib_wh, self.solver, judge)
        conf = scored(res)
        doubt = conf < self.lines_below if judge is not None else res.camera is None
        if not line_obs or not doubt:
            return res, max(conf, 0.0), False
        res_l = calibrate(kp, line_obs, None, calib_wh, self.solver, judge)
        conf_l = scored(res_l)
        if conf_l > conf:
            return res_l, conf_l, True
        return res, max(conf, 0.0), False


_LOCK_WAIT = threading.local()
"""Per thread: seconds the current batch waited for the model lock (another pipelined batch's model pass), which
its ``model`` timing leaves out."""


def _usable_image(item: ImageInput, color_order: str, id: str) -> np.ndarray | ImageResult:
    """The image as BGR, or the result that says why there is none (unreadable, not an image, too small)."""
    try:
        img = load_image(item, color_order)
    except ValueError as e:
        reason = "UNREADABLE_IMAGE" if isinstance(item, (str, Path)) else "INVALID_INPUT"
        return ImageResult(id, None, reason=f"{reason}: {e}")
    h, w = img.shape[:2]
    if min(w, h) < MIN_IMAGE_SIDE:
        return ImageResult(
            id, None, reason=f"IMAGE_TOO_SMALL: {w}x{h} (at least {MIN_IMAGE_SIDE} px a side)", image_wh=(w, h)
        )
    return img


def _default_id(item: ImageInput, i: int) -> str:
    return Path(item).stem if isinstance(item, (str, Path)) else str(i)
