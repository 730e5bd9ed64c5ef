"""Image -> camera: :class:`Calibrator`, the library's front door (``pitchcal.Calibrator``).

It runs a :class:`~pitchcal.pipeline.detector.Detector` (the keypoint and line networks, decoded) on one image or a
batch (numpy arrays in BGR or RGB, or file paths; any resolution) and a
:class:`~pitchcal.pipeline.solver.FrameSolver` on each image (the iterative voter, line intersections, refinement
and the image's own marking pixels).

Pixel frames: the model sees the image resized to its training input size (letterboxed when its shape is far from
the input's: :class:`~pitchcal.pipeline.detector.Placement`); decoded points are mapped to a
*calibration frame* of width 960 with the image's aspect ratio, or of height 540 for portrait and square-ish
images (the solver's pixel thresholds are tuned for 960 x 540: :mod:`pitchcal.evidence.frame`), and the camera
found there is rescaled to the input image's own pixels. Every returned camera, keypoint and line is in the input
image's pixels.

Data problems (an unreadable file, a 1x1 image, a grey frame with no pitch) are results with a ``reason``,
never exceptions; a missing or malformed weights file raises :class:`WeightsError` when the Calibrator is built.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, overload

import numpy as np

from pitchcal._lazy import prefetch
from pitchcal.calibrate import FailReason, SolverConfig
from pitchcal.evidence import MarkingEvidence, frame_evidence
from pitchcal.pipeline.detector import Detector, DirectPass
from pitchcal.pipeline.images import MIN_IMAGE_SIDE, ImageInput, default_id, load_image
from pitchcal.pipeline.result import ImageResult
from pitchcal.pipeline.solver import DETECTOR_SOLVER, FrameSolver
from pitchcal.pipeline.steps import Steps, run_steps
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_KEYPOINTS

__all__ = ["Calibrator", "DetectedBatch"]

_DETECTOR_ATTRS = ("device", "batch_size", "precision", "flip_test", "use_lines", "backend", "input_wh", "tall_input_wh",
                   "weights_keypoints", "weights_lines", "shared_lines", "keypoint_codec", "line_codec",
                   "line_input_wh", "threads")  # fmt: skip
_SOLVER_ATTRS = ("solver", "min_keypoint_confidence", "min_line_confidence", "lines_below", "refine_image",
                 "min_confidence")  # fmt: skip


class Calibrator:
    """Single images or batches -> cameras: a :class:`~pitchcal.pipeline.detector.Detector` (the networks) and a
    :class:`~pitchcal.pipeline.solver.FrameSolver` (the calibration), which a worker process runs on its own.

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
            right (test-time augmentation as in mmpose's ``flip_test``), on the images ``flip_below`` selects.
        flip_below: with ``flip_test`` and ``refine_image``, the mirrored pass runs only for the images whose
            camera from the image alone has an image confidence below this; their cameras are then computed
            again from the averaged maps. 0.9 (the default) mirrors 7-24% of the frames of the synthetic and
            real sets measured, for the flip test's accuracy (``bench/results/flip_below.md``), and 13-53% of
            broadcast video frames, whose confidences lie near 0.9; and the images without a camera, except
            where the direct pass finds too few keypoints for one (``TOO_FEW_POINTS``: close-ups, crowds, views
            without a pitch), which the mirror hardly ever rescued (``bench/results/flip_below.md``). 1.0: every
            image, in one pass with its mirror (twice the model time). Without ``refine_image`` every image is
            mirrored (no image confidence to select with).
        refine_image: refine each camera against the image's own marking pixels
            (:func:`pitchcal.evidence.refine_with_image`), kept only when the alignment improves, the
            keypoints still agree and no marking jumps to a neighbouring line. The result's ``confidence`` is
            then the image confidence (:func:`pitchcal.evidence.image_confidence`: the probability that
            the camera is right, from its alignment with the markings and the keypoints' agreement); without it,
            the engine's. The same score judges the engine's candidate cameras where the keypoints cannot tell
            them apart (:class:`pitchcal.evidence.ImageJudge`: symmetric label splits, rescue starts).
        min_confidence: cameras with a lower confidence are not returned (reason ``LOW_CONFIDENCE``).
        backend: ``onnx`` (ONNX Runtime's CPU provider; no torch: the embedded model's export ships in the package,
            another safetensors file is exported once into the user cache, an ``.onnx`` file runs as it is),
            ``torch`` (``pitchcal[train]``; CPU or CUDA) or ``auto``: onnx on the CPU, torch on CUDA.
        batch_size: at most this many images per model pass (a larger :meth:`calibrate_batch` goes through the
            model in slices of it; None: the whole batch at once). 32-128 suits a GPU.
        precision: ``fp32``, ``fp16`` (torch autocast on CUDA; ignored with a warning on the CPU), ``int8`` (the
            shipped statically quantised ONNX model, CPU: held-out real frames PCK@5 0.916 against fp32's 0.924,
            all@10 0.956 both, synthetic Score 0.878 against 0.879; its model pass 10-20% faster on an AVX2 CPU
            without VNNI, more where the CPU has int8 dot products) or ``auto``: fp16 on CUDA, fp32 on the CPU.
            The heatmaps are decoded in fp32 either way.
        threads: the model's intra-op threads (None: ``PITCHCAL_THREADS`` or the CPUs this process may use).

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
        flip_below: float = 0.9,
        refine_image: bool = True,
        min_confidence: float = 0.0,
        backend: str = "auto",
        batch_size: int | None = None,
        precision: str = "auto",
        threads: int | None = None,
    ) -> None:
        prefetch("scipy.optimize")  # for the first calibration, while the model loads and runs
        self.detector = Detector(
            weights_keypoints, weights_lines, device, input_wh, use_lines, flip_test, backend, batch_size,
            precision, threads,
        )  # fmt: skip
        self.flip_below = float(flip_below)
        self.frame_solver = FrameSolver(
            solver or DETECTOR_SOLVER, float(min_keypoint_confidence), float(min_line_confidence),
            float(lines_below), bool(refine_image), float(min_confidence),
        )  # fmt: skip

    def __getattr__(self, name: str) -> Any:
        """The settings of both halves read as the Calibrator's own (``cal.backend``, ``cal.solver``, ...)."""
        part = "detector" if name in _DETECTOR_ATTRS else "frame_solver" if name in _SOLVER_ATTRS else None
        if part is not None and part in self.__dict__:
            return getattr(self.__dict__[part], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def flip_adaptive(self) -> bool:
        """Whether the mirrored pass runs only where the camera from the image alone is in doubt (``flip_below``)."""
        return self.detector.flip_test and self.frame_solver.refine_image and self.flip_below < 1.0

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
        :class:`ImageResult` each, in order, as ``pitchcal calibrate`` runs them: the next batches of ``batch``
        images are decoded and go through the model (:meth:`detect_batch`) in one thread for each model pass the
        Detector runs at once, while the calling thread calibrates the batch before (:meth:`solve_batch`,
        :func:`pitchcal.run.staged_map`). The results are those of :meth:`calibrate_batch` on each batch.

        Args:
            ids: one per image (default: a path's stem, else the image's index in the stream); a different count
                raises ``ValueError``.
        """
        from pitchcal.run import batched, staged_map

        named = zip(images, ids, strict=True) if ids is not None else ((im, default_id(im, i)) for i, im in enumerate(images))

        def detect(chunk: list[tuple[ImageInput, str]]) -> DetectedBatch:
            return self.detect_batch([im for im, _ in chunk], color_order, [n for _, n in chunk])

        passes = self.detector.concurrent_passes
        for results in staged_map(detect, self.solve_steps, batched(named, batch), passes, passes):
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
        evidence: Sequence[MarkingEvidence] | None = None,
        mirror_first: bool = False,
    ) -> list[ImageResult]:
        """A batch of images (arrays and/or paths, any sizes) -> one :class:`ImageResult` each, in order.

        Unreadable or too small images get a result with a reason; the others go through the model together
        (in slices of ``batch_size``). ``solve_pool`` (a :class:`pitchcal.run.SolvePool` of this Calibrator's
        :attr:`frame_solver`) runs the per-image calibration in worker processes, with the same results; several threads may call this method on one
        Calibrator at once (the model passes take turns). :meth:`detect_batch` and :meth:`solve_batch` are its two
        halves, which :meth:`calibrate_many` and ``pitchcal calibrate`` run in different threads.
        ``evidence``: each image's marking evidence (:func:`pitchcal.evidence.marking_evidence` of its calibration
        frame) when the caller made it already, so that the image refinement does not make it again (once for
        both solves of an image the adaptive flip test doubts). ``mirror_first``: with the adaptive flip test,
        expect doubt: the images with enough keypoints for a camera get the flip test at once and one solve, of
        its result, instead of a solve of the direct pass that the doubt would throw away (the keyframe
        follower's choice on views where nearly every camera is doubted, :mod:`pitchcal.video.follow`).
        """
        batch = self._prepared(images, color_order, ids, evidence)
        for part in self._parts(batch):  # the kept maps of the adaptive flip test: one model batch at a time
            batch.place(part, run_steps(self._solve_part(self._detect_part(part), solve_pool, mirror_first)))
        return batch.results()

    def detect_batch(
        self,
        images: Sequence[ImageInput],
        color_order: str = "bgr",
        ids: Sequence[str] | None = None,
        evidence: Sequence[MarkingEvidence] | None = None,
    ) -> DetectedBatch:
        """The first half of :meth:`calibrate_batch` (the same arguments): the images read and through the model
        (every slice of ``batch_size`` at once, so keep batches small), not yet calibrated, with each image's marking
        evidence for the image refinement (unless given). Mostly outside the GIL (decoding, ONNX Runtime, OpenCV),
        so a thread can run it for the next batch while another calibrates this one."""
        batch = self._prepared(images, color_order, ids, evidence)
        batch.detected = [self._detect_part(part, with_evidence=True) for part in self._parts(batch)]
        return batch

    def solve_batch(
        self, batch: DetectedBatch, solve_pool: Any = None, mirror_first: bool = False
    ) -> list[ImageResult]:
        """The second half of :meth:`calibrate_batch`: a :meth:`detect_batch` result -> its results, in order
        (the same results as :meth:`calibrate_batch`; the flip test's mirrored passes run here)."""
        return run_steps(self.solve_steps(batch, solve_pool, mirror_first))

    def solve_steps(
        self, batch: DetectedBatch, solve_pool: Any = None, mirror_first: bool = False
    ) -> Steps[list[ImageResult]]:
        """:meth:`solve_batch` as steps (:func:`pitchcal.run.run_steps`): the generator calibrates, yields the
        flip test's mirrored model passes (callables) for its driver to run where it likes, and returns the
        results. :func:`pitchcal.run.staged_map` runs a batch's mirrored pass beside the next batch's
        calibration."""
        for part in batch.detected:
            batch.place(part.part, (yield from self._solve_part(part, solve_pool, mirror_first)))
        batch.detected = []
        return batch.results()

    def _prepared(
        self,
        images: Sequence[ImageInput],
        color_order: str,
        ids: Sequence[str] | None,
        evidence: Sequence[MarkingEvidence] | None,
    ) -> DetectedBatch:
        """The batch's images read (the unusable ones' results made), its ids and evidence checked."""
        n = len(images)
        names = list(ids) if ids is not None else [default_id(im, i) for i, im in enumerate(images)]
        if len(names) != n:
            raise ValueError(f"got {n} images and {len(names)} ids")
        if evidence is not None and len(evidence) != n:
            raise ValueError(f"got {n} images and {len(evidence)} evidence maps")
        batch = DetectedBatch(names, [None] * n, evidence)
        for i, item in enumerate(images):
            img = _usable_image(item, color_order, names[i])
            if isinstance(img, ImageResult):
                batch.out[i] = img
            else:
                batch.good.append(i)
                batch.imgs.append(img)
        return batch

    def _parts(self, batch: DetectedBatch) -> Iterator[_Part]:
        """The batch's model batches: the images of one network (tall frames have their own), in slices of
        ``batch_size``."""
        step = self.detector.batch_size or max(1, len(batch.imgs))
        for group in self.detector.groups(batch.imgs):
            for k in range(0, len(group), step):
                at = [batch.good[j] for j in group[k : k + step]]
                ev = None if batch.evidence is None else [batch.evidence[i] for i in at]
                yield _Part(at, [batch.imgs[j] for j in group[k : k + step]], [batch.names[i] for i in at], ev)

    def _detect_part(self, part: _Part, with_evidence: bool = False) -> _Detected:
        """One model batch through the model (with :attr:`flip_adaptive`, its direct pass only); ``with_evidence``:
        and each image's marking evidence, where another thread will calibrate the batch (:meth:`detect_batch`).
        :meth:`calibrate_batch` leaves it to the image refinement, made where it is needed: in the same thread, or
        in the workers of a ``solve_pool``, which would otherwise be sent each map beside its image."""
        det = self.detector
        t0 = time.perf_counter()
        det.take_lock_wait()
        direct = None
        if self.flip_adaptive:
            kps, lines, direct = det.detect_direct(part.imgs)
        else:
            kps, lines = det.detect(part.imgs)
        t_model = (time.perf_counter() - t0 - det.take_lock_wait()) / len(part.imgs)  # not another batch's turn
        if not with_evidence or part.evidence is not None or not self.frame_solver.refine_image:
            return _Detected(part, kps, lines, direct, t_model)
        # the image refinement's marking evidence, made here (OpenCV, mostly outside the GIL) rather than in the
        # thread that calibrates: in a folder run that thread is the one the others wait for
        t1 = time.perf_counter()
        part = replace(part, evidence=[frame_evidence(im) for im in part.imgs])
        return _Detected(part, kps, lines, direct, t_model, (time.perf_counter() - t1) / len(part.imgs))

    def _solve_part(self, detected: _Detected, solve_pool: Any, mirror_first: bool) -> Steps[list[ImageResult]]:
        """One model batch's detections -> its results (as steps: the mirrored passes are yielded); with
        :attr:`flip_adaptive`, the images in doubt get the flip test (``mirror_first``: the images with enough
        keypoints get it at once, :meth:`calibrate_batch`)."""
        part, kps, lines, direct, t_model = (detected.part, detected.kps, detected.lines, detected.direct,
                                             detected.t_model)  # fmt: skip
        imgs, names, evidence = part.imgs, part.names, part.evidence
        det = self.detector

        def solve(ks: list[int], kps: np.ndarray, lines: np.ndarray | None) -> list[ImageResult]:
            calls = [(names[i], imgs[i], kps[j], lines[j] if lines is not None else None,
                      evidence[i] if evidence is not None else None) for j, i in enumerate(ks)]  # fmt: skip
            out = solve_pool.solve(calls) if solve_pool is not None else [self.frame_solver.solve(*c) for c in calls]
            for res in out:  # the evidence made with the model pass is the image refinement's time too
                res.timings["refine_image"] = res.timings.get("refine_image", 0.0) + detected.t_evidence
            return out

        first = self._enough_keypoints(kps) if direct is not None and mirror_first else []
        rest = [i for i in range(len(imgs)) if i not in first]
        results: list[ImageResult | None] = [None] * len(imgs)
        if first and direct is not None:
            mirrored = yield functools.partial(self._mirrored_pass, imgs, direct, first)
            self._mirrored_solve(first, mirrored, t_model, solve, results)
        direct_results = solve(rest, kps[rest], None if lines is None else lines[rest]) if rest else []
        for i, res in zip(rest, direct_results, strict=True):
            res.timings["model"] = t_model
            res.mirrored = direct is None and det.flip_test
            results[i] = res
        if direct is not None:
            doubt = [i for i in rest if (r := results[i]) is not None and self.in_doubt(r)]
            if doubt:
                mirrored = yield functools.partial(self._mirrored_pass, imgs, direct, doubt)
                self._mirrored_solve(doubt, mirrored, t_model, solve, results)
        return [r for r in results if r is not None]

    def in_doubt(self, result: Any) -> bool | None:
        """Whether the adaptive flip test doubts a result (anything with ``camera``, ``confidence`` and ``reason``):
        no camera, or an image confidence below :attr:`flip_below`; None for too few keypoints to judge by (no
        camera with the reason TOO_FEW_POINTS), which the flip test leaves alone."""
        if result.camera is None and result.reason == FailReason.TOO_FEW_POINTS.name:
            return None
        return result.camera is None or result.confidence < self.flip_below

    def _enough_keypoints(self, kps: np.ndarray) -> list[int]:
        """The images whose direct pass found enough usable keypoints for the solver not to give up at once
        (TOO_FEW_POINTS, which the flip test leaves alone; lines may still fill in those images' points)."""
        cfg = self.frame_solver.solver
        conf = kps[:, :, 2]
        usable = (conf >= self.frame_solver.min_keypoint_confidence) & (conf > cfg.usable_confidence)
        return [int(i) for i in np.flatnonzero(np.count_nonzero(usable, axis=1) >= cfg.fewest_points)]

    def _mirrored_pass(
        self, imgs: list[np.ndarray], direct: DirectPass, which: list[int]
    ) -> tuple[np.ndarray, np.ndarray | None, float]:
        """The flip test's mirrored pass for ``imgs[which]``: (keypoints, lines, the model's seconds an image)."""
        det = self.detector
        t1 = time.perf_counter()
        det.take_lock_wait()
        kps_m, lines_m = det.detect_mirrored(imgs, direct, which)
        return kps_m, lines_m, (time.perf_counter() - t1 - det.take_lock_wait()) / len(which)

    def _mirrored_solve(
        self,
        which: list[int],
        mirrored: tuple[np.ndarray, np.ndarray | None, float],
        t_model: float,
        solve: Callable[[list[int], np.ndarray, np.ndarray | None], list[ImageResult]],
        results: list[ImageResult | None],
    ) -> None:
        """The solves of :meth:`_mirrored_pass`'s detections of ``imgs[which]``, into ``results``."""
        kps_m, lines_m, t_mirror = mirrored
        for i, res in zip(which, solve(which, kps_m, lines_m), strict=True):
            res.timings["model"] = t_model + t_mirror
            res.mirrored = True
            results[i] = res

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
        return img if isinstance(img, ImageResult) else self.frame_solver.solve(id, img, kp, ln)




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


@dataclass
class _Part:
    """One model batch of a :class:`DetectedBatch`: the positions of its images in the batch, the images, their
    ids and marking evidence."""

    at: list[int]
    imgs: list[np.ndarray]
    names: list[str]
    evidence: list[MarkingEvidence] | None


@dataclass
class _Detected:
    """A model batch after its pass: the decoded keypoints and lines, the direct pass the flip test may add its
    mirrored pass to, the model's seconds an image and those of the marking evidence made beside it."""

    part: _Part
    kps: np.ndarray
    lines: np.ndarray | None
    direct: DirectPass | None
    t_model: float
    t_evidence: float = 0.0


@dataclass
class DetectedBatch:
    """A batch between :meth:`Calibrator.detect_batch` and :meth:`Calibrator.solve_batch`: the results known
    already (unreadable and too small images) and the model batches of the others."""

    names: list[str]
    out: list[ImageResult | None]
    evidence: Sequence[MarkingEvidence] | None
    good: list[int] = field(default_factory=list)
    imgs: list[np.ndarray] = field(default_factory=list)
    detected: list[_Detected] = field(default_factory=list)

    def place(self, part: _Part, results: list[ImageResult]) -> None:
        for i, res in zip(part.at, results, strict=True):
            self.out[i] = res

    def results(self) -> list[ImageResult]:
        return [r for r in self.out if r is not None]
