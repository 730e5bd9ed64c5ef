"""Images -> detected keypoints and lines in the images' own pixels: model input, networks, flip test, decoding.

:class:`Detector` is the model half of :class:`pitchcal.Calibrator` (the other half is
:class:`pitchcal.pipeline.solver.FrameSolver`). It needs no torch on its default path (ONNX Runtime, numpy).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pitchcal.models.heatmaps import (
    CodecConfig,
    KeypointCodec,
    LineCodec,
    LineRidgeCodec,
    line_codec,
    resize_points,
)
from pitchcal.pipeline.networks import (
    PRECISIONS,
    TALL_INPUT_WH,
    ExportError,
    Network,
    WeightsError,
    default_threads,
    default_weights,
    is_embedded_default,
    open_network,
    resolve_backend,
    shipped_tall_onnx,
    torch_available,
)
from pitchcal.pipeline.tta import flipped_batch, merge_flipped, merge_keypoint_flip, merge_line_flip
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_KEYPOINTS
from pitchcal.poses import ASPECT_FACTOR

log = logging.getLogger(__name__)

__all__ = ["ASPECT_TOLERANCE", "Detector", "DirectPass", "Placement", "model_input"]


ASPECT_TOLERANCE = float(np.log(ASPECT_FACTOR))
"""Images whose aspect ratio is within a factor ``exp(ASPECT_TOLERANCE)`` (1.5) of the model input's are stretched
to it, as before; others are letterboxed. A portrait phone crop stretched 3x across shows the model markings at
angles it never saw: letterboxed, the default model calibrated 18 of 30 portrait crops of synthetic frames (37 % to
5 px) against 11 (27 %), and on a real portrait clip its cameras went from 74 to 195 of 414 frames at a far better
alignment. 4:3 and 2.2:1 crops calibrated the same either way (``bench/results/real_video.md``, "Letterboxed
model input")."""


@dataclass(frozen=True)
class Placement:
    """Where an image lies in the model input: resized to ``size`` (w, h) with its top-left corner at ``offset``
    (x, y) of a black ``input_wh`` canvas; ``size == input_wh`` and ``offset == (0, 0)`` when it is stretched."""

    size: tuple[int, int]
    offset: tuple[int, int]

    @classmethod
    def of(cls, image_wh: tuple[int, int], input_wh: tuple[int, int], stretch: bool = True) -> Placement:
        """The placement of an ``image_wh`` image in an ``input_wh`` input (see :data:`ASPECT_TOLERANCE`);
        ``stretch`` False: letterboxed whatever the shapes (the tall input, :data:`TALL_INPUT_WH`)."""
        (w, h), (iw, ih) = image_wh, input_wh
        if stretch and abs(np.log((w / h) / (iw / ih))) <= ASPECT_TOLERANCE:
            return cls((iw, ih), (0, 0))
        s = min(iw / w, ih / h)
        # the margins equal on both sides (the same parity as the input), so that the flip test's mirror of the
        # input mirrors the image in place
        rw, rh = (_same_parity(round(w * s), iw), _same_parity(round(h * s), ih))
        return cls((rw, rh), ((iw - rw) // 2, (ih - rh) // 2))

    def to_image(self, points: np.ndarray, image_wh: tuple[int, int]) -> np.ndarray:
        """(..., 2) model-input pixels -> the image's own pixels (NaN stays NaN)."""
        return resize_points(np.asarray(points, dtype=np.float64) - np.array(self.offset), self.size, image_wh)


def _same_parity(n: int, total: int) -> int:
    n = max(2, min(n, total))
    return n if (total - n) % 2 == 0 else n - 1


def model_input(imgs: Sequence[np.ndarray], wh: tuple[int, int], stretch: bool = True) -> np.ndarray:
    """BGR uint8 images of any sizes -> (B, 3, h, w) float32 RGB in [0, 1] at the model's input size ``wh``, each
    stretched or letterboxed as :meth:`Placement.of` says."""
    batch = np.zeros((len(imgs), wh[1], wh[0], 3), dtype=np.uint8)
    for b, im in enumerate(imgs):
        p = Placement.of((im.shape[1], im.shape[0]), wh, stretch)
        (x, y), (w, h) = p.offset, p.size
        batch[b, y : y + h, x : x + w] = cv2.cvtColor(cv2.resize(im, p.size, interpolation=cv2.INTER_AREA),
                                                      cv2.COLOR_BGR2RGB)  # fmt: skip
    # one float array, not a cast and then a quotient: each is a fresh 1.5 MB an image (the same bits)
    out = np.empty((len(imgs), 3, wh[1], wh[0]), dtype=np.float32)
    return np.divide(batch.transpose(0, 3, 1, 2), np.float32(255.0), out=out)


_Maps = tuple[np.ndarray, np.ndarray | None, np.ndarray | None]
"""A pass's keypoint maps, line maps (or None) and line presence logits (or None)."""


@dataclass(frozen=True)
class _Route:
    """The network a batch goes through and where its images lie in that network's input."""

    net: Network
    input_wh: tuple[int, int]
    stretch: bool  # Placement.of's: False for the tall input, letterboxed at the trained scale


@dataclass
class DirectPass:
    """A batch's pass on the images alone (their model inputs and maps), kept so that the flip test's mirrored
    pass can be added later for the images whose cameras need it (:meth:`Detector.detect_mirrored`)."""

    route: _Route
    x: np.ndarray
    lx: np.ndarray | None
    heat: np.ndarray
    line_heat: np.ndarray | None
    presence: np.ndarray | None


class _LockWait(threading.local):
    seconds = 0.0


class Detector:
    """The keypoint (and line) networks on a batch of images, with the codec's decoding.

    Args: as :class:`pitchcal.Calibrator` (weights, device, input size, lines, flip test, backend, batch size,
    precision); ``threads``: the model's intra-op threads (None: the CPUs this process may use).

    Raises:
        WeightsError: a weights file is missing or malformed, or what it needs (torch) is not installed.
    """

    def __init__(
        self,
        weights_keypoints: str | Path | None = None,
        weights_lines: str | Path | None = None,
        device: str = "cpu",
        input_wh: tuple[int, int] | None = None,
        use_lines: bool = True,
        flip_test: bool = True,
        backend: str = "auto",
        batch_size: int | None = None,
        precision: str = "auto",
        threads: int | None = None,
    ) -> None:
        self.device = _usable_device(device)
        if batch_size is not None and int(batch_size) < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        self.batch_size = int(batch_size) if batch_size is not None else None
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        cuda = self.device.startswith("cuda")
        if precision == "fp16" and not cuda:
            log.warning("fp16 runs on CUDA only; running fp32 on %s", self.device)
        self.precision = "int8" if precision == "int8" else ("fp16" if precision != "fp32" and cuda else "fp32")
        self.flip_test = bool(flip_test)
        self.use_lines = bool(use_lines)
        self.threads = default_threads() if threads is None else int(threads)
        from pitchcal.run import usable_cpus  # as default_threads: imported where used

        # pipelined batches sharing a Detector take turns for the model, as many passes at once as their threads
        # leave CPUs for (one with the default threads; two with half the CPUs each, as `pitchcal calibrate` gives
        # a folder run: pitchcal.run.pipelined_model_threads)
        self.concurrent_passes = 1 if cuda else max(1, usable_cpus() // max(1, self.threads))
        self._model_lock = threading.BoundedSemaphore(self.concurrent_passes)
        self._lock_wait = _LockWait()

        kp_path = Path(weights_keypoints) if weights_keypoints is not None else default_weights("keypoints")
        if kp_path is None:
            raise WeightsError("no keypoint weights given and no embedded default model is shipped")
        self.weights_keypoints = kp_path
        self.backend = resolve_backend(backend, self.device, kp_path)
        if self.precision == "int8" and self.backend != "onnx":
            raise WeightsError("--precision int8 runs on the ONNX backend (CPU) only")
        self.keypoint_net: Network = self._open_keypoints(kp_path, backend)
        trained_wh = _trained_wh(self.keypoint_net)
        self.input_wh: tuple[int, int] = (int(input_wh[0]), int(input_wh[1])) if input_wh is not None else trained_wh
        if self.input_wh != trained_wh and self.backend == "onnx":
            self._fall_back_to_torch(f"the ONNX export serves its trained input size {trained_wh}")
        self.keypoint_codec = KeypointCodec(CodecConfig(**self.keypoint_net.meta["codec"]))
        self._open_lines(weights_lines, input_wh)
        self.tall_input_wh: tuple[int, int] | None = self._tall_input_wh(input_wh)
        self._tall: _Route | None = None  # opened for the first tall batch
        self._tall_open = threading.Lock()

    def _tall_input_wh(self, input_wh: tuple[int, int] | None) -> tuple[int, int] | None:
        """:data:`TALL_INPUT_WH` where the tall export serves this detector: the embedded default's weights on ONNX
        Runtime in fp32 at the trained input size, without a line network (the export holds keypoints only)."""
        served = (
            self.backend == "onnx" and self.precision == "fp32" and input_wh is None
            and is_embedded_default(self.weights_keypoints, "keypoints") and not self.has_lines
        )  # fmt: skip
        return TALL_INPUT_WH if served and shipped_tall_onnx() is not None else None

    def is_tall(self, image_wh: tuple[int, int]) -> bool:
        """Whether an image goes through the tall export: letterboxed in the trained input (narrower than it by
        more than :data:`ASPECT_TOLERANCE`) and, at the trained input's scale, no wider than the tall input."""
        if self.tall_input_wh is None:
            return False
        (w, h), (iw, ih) = image_wh, self.input_wh
        return Placement.of(image_wh, self.input_wh).size[0] < iw and round(w * ih / h) <= self.tall_input_wh[0]

    def _route(self, imgs: Sequence[np.ndarray]) -> _Route:
        """The network of a batch (all tall or none: :meth:`groups`)."""
        if imgs and self.is_tall((imgs[0].shape[1], imgs[0].shape[0])):
            return self._tall_route()
        return self._wide_route()

    def _wide_route(self) -> _Route:
        return _Route(self.keypoint_net, self.input_wh, True)

    def _tall_route(self) -> _Route:
        """The tall export, opened by the first batch that needs it (a session costs ~0.1 s and memory)."""
        with self._tall_open:
            if self._tall is None:
                path = shipped_tall_onnx()
                assert path is not None and self.tall_input_wh is not None
                self._tall = _Route(self._open(path, "keypoints"), self.tall_input_wh, False)
        return self._tall

    def groups(self, imgs: Sequence[np.ndarray]) -> list[list[int]]:
        """The positions of ``imgs`` by the network they go through (the wide ones, then the tall ones; each in
        order): a batch of :meth:`detect_direct` takes one group."""
        tall = [self.is_tall((im.shape[1], im.shape[0])) for im in imgs]
        return [g for g in ([i for i, t in enumerate(tall) if not t], [i for i, t in enumerate(tall) if t]) if g]

    def _open(self, path: Path, task: str) -> Network:
        return open_network(path, task, self.backend, self.device, self.precision, self.threads)

    def _open_keypoints(self, path: Path, asked: str) -> Network:
        """The keypoint network; with ``auto``, weights whose ONNX export fails run on torch (said once)."""
        try:
            return self._open(path, "keypoints")
        except ExportError as e:
            if asked != "auto" or not torch_available():
                raise
            log.warning("ONNX backend unavailable (%s); running torch", e)
            self.backend = "torch"
            return self._open(path, "keypoints")

    def _fall_back_to_torch(self, why: str) -> None:
        if not torch_available():
            raise WeightsError(f"{why}; another --input-size needs the torch backend: pip install 'pitchcal[train]'")
        log.warning("%s; running torch at %s", why, self.input_wh)
        self.backend = "torch"
        self.keypoint_net = self._open(self.weights_keypoints, "keypoints")

    def _open_lines(self, weights_lines: str | Path | None, input_wh: tuple[int, int] | None) -> None:
        """Lines: a separate line model when one is given, else the keypoint model's own head, else the default."""
        meta = self.keypoint_net.meta
        self.shared_lines = self.use_lines and weights_lines is None and "line_codec" in meta
        self.line_net: Network | None = None
        self.line_codec: LineCodec | LineRidgeCodec | None = None
        self.line_input_wh: tuple[int, int] | None = None
        ln_path = None
        if self.use_lines and not self.shared_lines:
            ln_path = Path(weights_lines) if weights_lines is not None else default_weights("lines")
        self.weights_lines = ln_path
        if self.shared_lines:
            self.line_codec = line_codec(CodecConfig(**meta["line_codec"]))
            self.line_input_wh = self.input_wh
        elif ln_path is not None:
            self.line_net = self._open(ln_path, "lines")
            self.line_codec = line_codec(CodecConfig(**self.line_net.meta["codec"]))
            self.line_input_wh = self.input_wh if input_wh is not None else _trained_wh(self.line_net)

    # ------------------------------------------------------------------------------------------ running
    @property
    def has_lines(self) -> bool:
        return self.line_codec is not None and self.line_input_wh is not None

    def detect(self, imgs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        """BGR images -> ((B, 57, 3) x, y, confidence and (B, 23, 2, 3) line points + confidence, or None), all in
        each *input image's* pixels, with the flip test on every image when it is on. More than ``batch_size``
        images go through the networks in slices."""
        groups = self.groups(imgs)
        if len(groups) > 1:  # tall and wide images: each through its network, back in order
            kps = np.empty((len(imgs), NUM_KEYPOINTS, 3))
            for g in groups:
                kps[g] = self.detect([imgs[i] for i in g])[0]
            return kps, None  # tall images have no line network (_tall_input_wh)
        step = self.batch_size or max(1, len(imgs))
        if len(imgs) > step:
            parts = [self.detect(imgs[k : k + step]) for k in range(0, len(imgs), step)]
            ln_parts = [p[1] for p in parts if p[1] is not None]
            return np.concatenate([p[0] for p in parts]), np.concatenate(ln_parts) if ln_parts else None
        route = self._route(imgs)
        x, lx = self._inputs(imgs, route)
        heat, line_heat, presence = self._locked(lambda: self._forward(x, lx, route=route))
        return self._decode(imgs, heat, line_heat, presence, route)

    def detect_direct(self, imgs: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None, DirectPass]:
        """:meth:`detect` without the mirror, and the pass itself, to which :meth:`detect_mirrored` adds the mirror
        for the images that need it (the adaptive flip test). One pass for the batch, which is one of :meth:`groups`:
        the caller slices and groups."""
        route = self._route(imgs)
        x, lx = self._inputs(imgs, route)
        heat, line_heat, presence = self._locked(lambda: self._forward(x, lx, mirror=False, route=route))
        kps, lines = self._decode(imgs, heat, line_heat, presence, route)
        return kps, lines, DirectPass(route, x, lx, heat, line_heat, presence)

    def detect_mirrored(
        self, imgs: Sequence[np.ndarray], direct: DirectPass, which: Sequence[int]
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The flip test's result for ``imgs[which]`` (as :meth:`detect` gives it with the flip test on): their
        mirrors through the networks, merged with their maps of the ``direct`` pass."""
        return self._decode([imgs[i] for i in which], *self.mirrored_maps(direct, which), route=direct.route)

    def mirrored_maps(self, direct: DirectPass, which: Sequence[int]) -> _Maps:
        """The flip test's maps of the images ``which`` of a direct pass (what :meth:`_forward` gives with the
        mirror in the same pass): the mirrors' pass, flipped back, relabelled and averaged with the direct maps."""
        idx = np.asarray(which, dtype=int)
        x_m = np.ascontiguousarray(direct.x[idx][..., ::-1])
        lx_m = None if direct.lx is None else np.ascontiguousarray(direct.lx[idx][..., ::-1])
        heat_m, line_m, pres_m = self._locked(lambda: self._forward(x_m, lx_m, mirror=False, route=direct.route))
        n = len(idx)
        heat = direct.heat[idx]  # a copy: the direct pass keeps its maps
        heat = merge_flipped(heat, heat_m, out=heat)
        if direct.line_heat is None or line_m is None:
            return heat, None, None
        pres = None if direct.presence is None or pres_m is None else np.concatenate([direct.presence[idx], pres_m])
        line_heat, presence = merge_line_flip(np.concatenate([direct.line_heat[idx], line_m]), pres, n)
        return heat, line_heat, presence

    def _inputs(self, imgs: Sequence[np.ndarray], route: _Route | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The model inputs of the keypoint network and, when it has another size, of the line network (``route``:
        the batch's network, default :meth:`_route`'s)."""
        route = route or self._route(imgs)
        # resizing (cv2, GIL released) overlaps another thread's model pass
        x = model_input(imgs, route.input_wh, route.stretch)
        lx = None
        if self.line_net is not None and self.line_input_wh is not None:
            lx = x if self.line_input_wh == self.input_wh else model_input(imgs, self.line_input_wh)
        return x, lx

    def _locked(self, run: Callable[[], _Maps]) -> _Maps:
        """A model pass, taking turns with other threads' (``_model_lock``); the wait is counted apart."""
        t_wait = time.perf_counter()
        with self._model_lock:
            self._lock_wait.seconds += time.perf_counter() - t_wait
            return run()

    def _decode(
        self,
        imgs: Sequence[np.ndarray],
        heat: np.ndarray,
        line_heat: np.ndarray | None,
        presence: np.ndarray | None,
        route: _Route | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Maps -> keypoints and line points in each input image's pixels (see :meth:`detect`)."""
        route = route or self._route(imgs)
        pts, conf = self.keypoint_codec.decode(heat)
        kps = np.empty((len(imgs), NUM_KEYPOINTS, 3))
        for b, im in enumerate(imgs):
            wh = (im.shape[1], im.shape[0])
            kps[b, :, :2] = Placement.of(wh, route.input_wh, route.stretch).to_image(pts[b], wh)
            kps[b, :, 2] = conf[b]
        if line_heat is None or self.line_codec is None or self.line_input_wh is None:
            return kps, None
        dec = self.line_codec.decode(line_heat, presence)
        ends, lconf = dec["endpoints"].astype(np.float64), dec["confidence"].astype(np.float64)
        lines = np.empty((len(imgs), len(LINE_MODEL_CLASSES), 2, 3))
        for b, im in enumerate(imgs):
            src = (im.shape[1], im.shape[0])
            place = Placement.of(src, self.line_input_wh)
            lines[b, :, :, :2] = place.to_image(ends[b].reshape(-1, 2), src).reshape(-1, 2, 2)
            lines[b, :, :, 2] = lconf[b][:, None]
        return kps, lines

    def take_lock_wait(self) -> float:
        """Seconds this thread's last batches waited for another batch's model pass (and reset the count)."""
        s, self._lock_wait.seconds = self._lock_wait.seconds, 0.0
        return s

    def _forward(
        self, x: np.ndarray, lx: np.ndarray | None, mirror: bool | None = None, route: _Route | None = None
    ) -> _Maps:
        """Networks on the batch (and its mirror with the flip test, in the same pass) -> keypoint maps, line maps,
        presence. ``mirror`` None: as ``flip_test`` says; ``route`` None: the trained input's network."""
        route = route or self._wide_route()
        n = len(x)
        flip = self.flip_test if mirror is None else mirror
        out = route.net(flipped_batch(x) if flip else x)
        assert out.keypoints is not None
        maps = out.keypoints
        heat = merge_keypoint_flip(maps, n, in_place=maps.flags.writeable) if flip else maps
        line_heat, presence = (out.line_maps, out.presence) if self.shared_lines else (None, None)
        if self.line_net is not None and lx is not None:
            lo = self.line_net(flipped_batch(lx) if flip else lx)
            line_heat, presence = lo.line_maps, lo.presence
        if line_heat is not None and flip:
            line_heat, presence = merge_line_flip(line_heat, presence, n)
        return heat, line_heat, presence


def _trained_wh(net: Network) -> tuple[int, int]:
    wh = net.meta.get("input_wh") or (480, 270)
    return int(wh[0]), int(wh[1])


def _usable_device(device: str) -> str:
    """``cuda`` without torch or without a GPU -> ``cpu``, with a warning."""
    if device.startswith("cuda"):
        try:
            import torch

            ok = bool(torch.cuda.is_available())
        except ImportError:
            ok = False
        if not ok:
            log.warning("CUDA is not available; running on the CPU")
            return "cpu"
    return device
