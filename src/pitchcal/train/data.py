"""Training data: SoccerNet-format folders and synthetic frames drawn on the fly, with the paper's augmentations.

A sample (what :meth:`FrameDataset.__getitem__` returns) is a dict of tensors at the model input size [w, h]:

- ``image``: (3, h, w) float32 RGB in [0, 1];
- ``keypoints``: (57, 2) float32 input pixels, NaN = absent; ``keypoints_known``: (57,) bool (False = unknown,
  not annotated, as opposed to absent);
- ``lines``: (23, 2, 2) float32 input pixels, NaN = absent; ``lines_known``: (23,) bool;
- ``image_wh``: (2,) int64 size of the source frame (keypoints in its pixels come from
  :func:`pitchcal.models.heatmaps.resize_points`).

Targets (heatmaps) are made in the training loop, batched, by the codec of the run's config.

Data specs (``pitchcal train --data``): ``synthetic``; a split folder of ``<id>.jpg`` + ``<id>.json`` (what
``pitchcal synth`` writes); a SoccerNet-Calibration root holding such ``train/`` (and ``valid/``) folders; or a
folder and ``synthetic`` together, mixed in one run (:class:`MixedDataset`, ``data.synthetic_fraction``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from pitchcal.models.heatmaps import resize_points
from pitchcal.pipeline.images import read_image
from pitchcal.pitch import (
    FLIP_KEYPOINTS,
    FLIP_LINES,
    FLIP_X,
    LINE_LINE_SOURCES,
    NUM_KEYPOINTS,
    NUM_LINES,
    ROTATE_KEYPOINTS,
    ROTATE_LINES,
    SOCCERNET_PITCH,
    Plane,
)
from pitchcal.train import augment_real

logger = logging.getLogger(__name__)

__all__ = [
    "AugmentConfig",
    "DataConfig",
    "FolderSource",
    "FrameDataset",
    "MixedDataset",
    "Record",
    "SyntheticSource",
    "augment",
    "flip_record",
    "make_source",
    "make_train_dataset",
    "resolve_folder",
    "warp_record",
]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


@dataclass(frozen=True)
class AugmentConfig:
    """The paper's augmentations, each applied with its probability (0.5 as the paper).

    Attributes:
        p_flip: horizontal flip with the left/right relabelling of keypoints and lines, then the L/R remap.
        p_noise: additive Gaussian noise of std U(0, noise_std_max) (0-255 scale).
        p_color: brightness U(1±r) x per-channel colour U(1±r), then contrast U(1±r) about the channel mean.

    The real-footage augmentations (:mod:`pitchcal.train.augment_real`) are off by default (probability 0, so
    older configs train as before): ``p_geometric`` (zoom in ``scale_range``, aspect ``exp(±aspect_jitter)``,
    rotation ``±rotation_deg``, corners moved up to ``perspective`` of the frame; labels move with the image),
    ``p_hsv`` (hue, saturation, white balance), ``p_cutout`` (up to ``cutout_max`` occluders), ``p_overlay``
    (score bug, logo or banner), ``p_blur`` (defocus or motion, sigma up to ``blur_sigma_max`` px) and
    ``p_jpeg`` (re-encoding at a quality in ``jpeg_quality``).
    """

    p_flip: float = 0.5
    p_noise: float = 0.5
    noise_std_max: float = 30.0
    p_color: float = 0.5
    color_range: float = 0.2
    p_geometric: float = 0.0
    scale_range: tuple[float, float] = (0.9, 1.4)
    aspect_jitter: float = 0.08
    rotation_deg: float = 3.0
    perspective: float = 0.03
    p_hsv: float = 0.0
    hue_deg: float = 10.0
    saturation: float = 0.35
    white_balance: float = 0.1
    p_cutout: float = 0.0
    cutout_max: int = 4
    p_overlay: float = 0.0
    p_blur: float = 0.0
    blur_sigma_max: float = 1.5
    p_jpeg: float = 0.0
    jpeg_quality: tuple[int, int] = (25, 90)


@dataclass(frozen=True)
class DataConfig:
    """Where frames come from and at which size the model sees them.

    Attributes:
        input_wh: model input size [w, h]; frames are resized to it (INTER_AREA).
        synthetic_seed: seed of the synthetic training frames.
        frames_per_epoch: synthetic frames per epoch (an epoch of a folder is the folder).
        synthetic_pool: 0 = fresh frames every epoch; N > 0 = cycle over N frames kept in memory.
        synth: overrides of :class:`pitchcal.synth.SynthConfig` fields.
        render_at_input_size: render the training frames directly at ``input_wh`` (about 3x cheaper than
            rendering 960x540 and resizing); validation frames are always rendered at ``synth.image_wh`` and
            resized, as inference resizes real frames.
        val_seed: seed of the synthetic validation frames (never used for training).
        val_frames: number of synthetic validation frames (kept in memory).
        batch_size: images per step (per process under DDP).
        synthetic_fraction: runs mixing a folder with synthetic frames (``--data DIR --data synthetic``): the
            share of synthetic frames in every batch (0 < f < 1); an epoch is every folder frame once plus
            ``f / (1 − f)`` times as many fresh synthetic frames. Ignored by single-source runs.
    """

    input_wh: tuple[int, int] = (480, 270)
    synthetic_seed: int = 0
    frames_per_epoch: int = 512
    synthetic_pool: int = 0
    synth: Mapping[str, Any] = field(default_factory=dict)
    render_at_input_size: bool = False
    val_seed: int = 1_000_003
    val_frames: int = 64
    batch_size: int = 8
    synthetic_fraction: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.synthetic_fraction < 1.0:
            raise ValueError(f"data.synthetic_fraction must be in (0, 1), got {self.synthetic_fraction}")


@dataclass
class Record:
    """A frame before augmentation, at the model input size (see the module docstring for the fields).

    ``annotation`` is the SoccerNet-normalised annotation (used for the left/right remap after a flip), or None.
    """

    image_bgr: np.ndarray  # (h, w, 3) uint8
    keypoints: np.ndarray  # (57, 2) float64
    keypoints_known: np.ndarray  # (57,) bool
    lines: np.ndarray  # (23, 2, 2) float64
    lines_known: np.ndarray  # (23,) bool
    image_wh: tuple[int, int]
    annotation: dict[str, list[dict[str, float]]] | None = None


def _flip_annotation(annotation: Mapping[str, Any]) -> dict[str, list[dict[str, float]]]:
    """Mirror a normalised annotation: x -> 1 − x and every class renamed by :data:`FLIP_X`."""
    out: dict[str, list[dict[str, float]]] = {}
    for name, pts in annotation.items():
        out[FLIP_X.get(name, name)] = [{"x": 1.0 - float(p["x"]), "y": float(p["y"])} for p in pts]
    return out


_REMAP_WARNED = False


def _needs_remap(annotation: Mapping[str, Any] | None, image_wh: tuple[int, int]) -> bool:
    """Whether the annotations module's left/right remap relabels this annotation (180° symmetry)."""
    global _REMAP_WARNED
    if annotation is None:
        return False
    try:
        from pitchcal.annotations import derive
    except ImportError:
        if not _REMAP_WARNED:
            logger.warning("pitchcal.annotations is not available: no left/right remap of synthetic frames")
            _REMAP_WARNED = True
        return False
    return bool(derive(annotation, image_wh[0], image_wh[1]).remapped)


def _rotate_labels(rec: Record) -> Record:
    return Record(
        rec.image_bgr,
        rec.keypoints[ROTATE_KEYPOINTS],
        rec.keypoints_known[ROTATE_KEYPOINTS],
        rec.lines[ROTATE_LINES],
        rec.lines_known[ROTATE_LINES],
        rec.image_wh,
        rec.annotation,
    )


def flip_record(rec: Record) -> Record:
    """Horizontal flip: image mirrored, ``x -> w − 1 − x``, and labels relabelled by the x -> −x pitch symmetry.

    ``keypoints[perm[i]] = flipped(keypoints[i])`` with ``perm`` = ``Pitch.keypoint_permutation(-1, 1)`` (an
    involution, so indexing by ``perm`` is the same); likewise the 23 lines. The annotation is flipped too.
    """
    w = rec.image_bgr.shape[1]
    kp = rec.keypoints.copy()
    kp[:, 0] = w - 1 - kp[:, 0]
    ln = rec.lines.copy()
    ln[..., 0] = w - 1 - ln[..., 0]
    return Record(
        np.ascontiguousarray(rec.image_bgr[:, ::-1]),
        kp[FLIP_KEYPOINTS],
        rec.keypoints_known[FLIP_KEYPOINTS],
        ln[FLIP_LINES],
        rec.lines_known[FLIP_LINES],
        rec.image_wh,
        None if rec.annotation is None else _flip_annotation(rec.annotation),
    )


def warp_record(rec: Record, h: np.ndarray, rng: np.random.Generator) -> Record:
    """The record through a source -> output homography: image warped, keypoints moved, segments clipped."""
    wh = (rec.image_bgr.shape[1], rec.image_bgr.shape[0])
    lines = augment_real.clip_segments(augment_real.apply_homography(h, rec.lines), wh)
    return Record(
        augment_real.warp_image(rec.image_bgr, h, rng),
        augment_real.apply_homography(h, rec.keypoints),
        rec.keypoints_known,
        lines,
        rec.lines_known,
        rec.image_wh,
        None,
    )


def _real_footage(img: np.ndarray, config: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """The photometric real-footage augmentations (each with its probability) on a uint8 image."""
    if rng.random() < config.p_hsv:
        img = augment_real.hsv_jitter(img, rng, config.hue_deg, config.saturation, config.white_balance)
    if rng.random() < config.p_cutout:
        img = augment_real.cutouts(img, rng, config.cutout_max)
    if rng.random() < config.p_overlay:
        img = augment_real.add_overlay(img, rng)
    if rng.random() < config.p_blur:
        img = augment_real.blur(img, rng, config.blur_sigma_max)
    return img


def augment(rec: Record, config: AugmentConfig, rng: np.random.Generator) -> Record:
    """Flip (+ relabel + remap), geometry, colour, the real-footage effects, noise and JPEG, each with its
    probability. Returns a new record."""
    if rng.random() < config.p_flip:
        rec = flip_record(rec)
        if _needs_remap(rec.annotation, rec.image_wh):
            rec = _rotate_labels(rec)
    if rng.random() < config.p_geometric:
        wh = (rec.image_bgr.shape[1], rec.image_bgr.shape[0])
        h = augment_real.random_warp(
            wh, rng, config.scale_range, config.aspect_jitter, config.rotation_deg, config.perspective
        )
        rec = warp_record(rec, h, rng)
    img = _real_footage(rec.image_bgr, config, rng).astype(np.float32)
    if rng.random() < config.p_color:
        r = config.color_range
        gain = rng.uniform(1 - r, 1 + r) * rng.uniform(1 - r, 1 + r, size=3)
        img = img * gain.astype(np.float32)
        mean = img.reshape(-1, 3).mean(axis=0)
        img = (img - mean) * np.float32(rng.uniform(1 - r, 1 + r)) + mean
    if rng.random() < config.p_noise:
        std = rng.uniform(0, config.noise_std_max)
        img = img + rng.normal(0.0, std, size=img.shape).astype(np.float32)
    img_u8 = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < config.p_jpeg:
        img_u8 = augment_real.jpeg(img_u8, rng, config.jpeg_quality)
    return Record(
        img_u8, rec.keypoints, rec.keypoints_known, rec.lines, rec.lines_known, rec.image_wh, rec.annotation
    )


def to_sample(rec: Record) -> dict[str, torch.Tensor]:
    """A record -> the sample dict of tensors (module docstring)."""
    rgb = cv2.cvtColor(rec.image_bgr, cv2.COLOR_BGR2RGB)
    return {
        "image": torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0),
        "keypoints": torch.from_numpy(rec.keypoints.astype(np.float32)),
        "keypoints_known": torch.from_numpy(rec.keypoints_known.astype(bool)),
        "lines": torch.from_numpy(rec.lines.astype(np.float32)),
        "lines_known": torch.from_numpy(rec.lines_known.astype(bool)),
        "image_wh": torch.tensor(rec.image_wh, dtype=torch.int64),
    }


def _resize(image_bgr: np.ndarray, input_wh: tuple[int, int]) -> np.ndarray:
    h, w = image_bgr.shape[:2]
    if (w, h) == tuple(input_wh):
        return image_bgr
    return cv2.resize(image_bgr, tuple(input_wh), interpolation=cv2.INTER_AREA)


class SyntheticSource:
    """Synthetic frames ``render_frame(seed, index)`` at the model input size, optionally cached.

    Labels are the renderer's exact keypoints and visible line segments; frames whose annotation the
    annotations module would remap (the 180° ambiguity of behind-the-goal views) are relabelled the same way.
    """

    def __init__(
        self,
        seed: int,
        input_wh: tuple[int, int],
        synth: Mapping[str, Any] | None = None,
        cache: bool = False,
    ):
        from pitchcal.synth import SynthConfig
        from pitchcal.typed_config import from_dict

        self.seed = seed
        self.input_wh = (int(input_wh[0]), int(input_wh[1]))
        self.synth_config = from_dict(SynthConfig, dict(synth or {}), "data.synth")
        self._cache: dict[int, Record] | None = {} if cache else None

    def record(self, index: int) -> Record:
        if self._cache is not None and index in self._cache:
            return self._cache[index]
        from pitchcal.synth import render_frame

        frame = render_frame(self.seed, index, self.synth_config)
        h, w = frame.image.shape[:2]
        rec = Record(
            _resize(frame.image, self.input_wh),
            resize_points(frame.keypoints, (w, h), self.input_wh),
            np.ones(NUM_KEYPOINTS, dtype=bool),
            resize_points(frame.lines, (w, h), self.input_wh),
            np.ones(NUM_LINES, dtype=bool),
            (w, h),
            frame.annotation,
        )
        if _needs_remap(rec.annotation, rec.image_wh):
            rec = _rotate_labels(rec)
        if self._cache is not None:
            self._cache[index] = rec
        return rec


_GROUND = set(SOCCERNET_PITCH.plane_indices(Plane.GROUND).tolist())
_LINE_LINE = {int(k) for k in LINE_LINE_SOURCES}


@dataclass(frozen=True)
class _Labels:
    """A folder frame's derived targets at the model input size (what the folder source caches)."""

    keypoints: np.ndarray  # (57, 2)
    keypoints_known: np.ndarray  # (57,)
    lines: np.ndarray  # (23, 2, 2)
    image_wh: tuple[int, int]


def _folder_labels(
    json_path: Path, image_wh: tuple[int, int], input_wh: tuple[int, int], flip: bool
) -> _Labels | None:
    """``derive`` of the (flipped) annotation, resized to ``input_wh``; None (logged) if it is unreadable."""
    from pitchcal.annotations import AnnotationError, derive, load_annotation

    try:
        annotation = load_annotation(json_path)
    except AnnotationError as exc:
        logger.warning("bad annotation %s: %s", json_path, exc)
        return None
    w, h = image_wh
    if flip:
        annotation = _flip_annotation(annotation)
    d = derive(annotation, w, h)
    kp = np.asarray(d.keypoints, dtype=np.float64)
    known = np.ones(NUM_KEYPOINTS, dtype=bool)
    n_ground = sum(1 for i in _GROUND if np.isfinite(kp[i]).all())
    if "homography" not in d.sources and n_ground < 4:
        # no homography could be made: the points it would have filled are unknown, not absent
        for i in range(NUM_KEYPOINTS):
            if i not in _LINE_LINE and not np.isfinite(kp[i]).all():
                known[i] = False
    return _Labels(
        resize_points(kp, (w, h), input_wh),
        known,
        resize_points(np.asarray(d.lines, dtype=np.float64), (w, h), input_wh),
        (w, h),
    )


class FolderSource:
    """A SoccerNet-Calibration split folder: ``<id>.jpg`` (or .png) + ``<id>.json``; targets via ``derive``.

    A flip is applied to the annotation before ``derive`` (so its left/right remap sees the flipped frame).
    The derived targets are cached per (id, flip) (``derive`` costs ~20 ms a frame); the images are read
    again for every sample unless ``cache_images`` (a real training set at 480x270 is ~0.4 MB a frame per
    flip). Frames that cannot be read are skipped with a warning.
    """

    def __init__(self, folder: str | Path, input_wh: tuple[int, int], cache_images: bool = False):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"data folder {self.folder} does not exist")
        self.input_wh = (int(input_wh[0]), int(input_wh[1]))
        pairs = []
        for img in sorted(self.folder.iterdir()):
            if img.suffix.lower() in IMAGE_SUFFIXES and img.with_suffix(".json").is_file():
                pairs.append((img, img.with_suffix(".json")))
        if not pairs:
            raise FileNotFoundError(f"no <id>.jpg + <id>.json pairs in {self.folder}")
        self.pairs = pairs
        self.cache_images = cache_images
        self._labels: dict[tuple[int, bool], _Labels | None] = {}
        self._images: dict[tuple[int, bool], np.ndarray | None] = {}

    def _image(self, index: int, flip: bool) -> np.ndarray | None:
        """(h, w, 3) uint8 BGR at the source size (flipped), or None when unreadable (logged once per flip)."""
        key = (index, flip)
        if key in self._images:
            return self._images[key]
        path = self.pairs[index][0]
        try:
            image = read_image(path)
        except ValueError:
            image = None
        if image is None:
            logger.warning("unreadable image %s: skipped", path)
            self._images[key] = None  # never retried
            return None
        if flip:
            image = np.ascontiguousarray(image[:, ::-1])
        if self.cache_images:
            self._images[key] = image
        return image

    def __len__(self) -> int:
        return len(self.pairs)

    def record(self, index: int, flip: bool = False) -> Record | None:
        """Frame ``index`` (flipped) at the model input size, or None when its image or json is unreadable."""
        key = (index, flip)
        if key in self._labels and self._labels[key] is None:
            return None
        image = self._image(index, flip)
        if image is None:
            self._labels[key] = None
            return None
        if key not in self._labels:
            h, w = image.shape[:2]
            self._labels[key] = _folder_labels(self.pairs[index][1], (w, h), self.input_wh, flip)
        labels = self._labels[key]
        if labels is None:
            return None
        return Record(
            _resize(image, self.input_wh),
            labels.keypoints,
            labels.keypoints_known,
            labels.lines,
            np.ones(NUM_LINES, dtype=bool),
            labels.image_wh,
            None,
        )


class FrameDataset(torch.utils.data.Dataset):
    """Map-style dataset over a source; :meth:`set_epoch` picks the epoch's synthetic frames and augmentations.

    Args:
        source: a :class:`SyntheticSource` or :class:`FolderSource`.
        length: samples per epoch (synthetic) - ignored for folders.
        pool: synthetic only: 0 = frame ``epoch·length + i``; N = frame ``(epoch·length + i) mod N``.
        augment_config: None = no augmentation (validation).
        seed: seeds the augmentation RNG together with (epoch, index).
    """

    def __init__(
        self,
        source: SyntheticSource | FolderSource,
        length: int = 0,
        pool: int = 0,
        augment_config: AugmentConfig | None = None,
        seed: int = 0,
    ):
        self.source = source
        self.length = len(source) if isinstance(source, FolderSource) else int(length)
        self.pool = pool
        self.augment_config = augment_config
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, self.epoch, i])
        if isinstance(self.source, FolderSource):
            return _folder_sample(self.source, i, rng, self.augment_config)
        index = self.epoch * self.length + i
        if self.pool:
            index %= self.pool
        return _synthetic_sample(self.source, index, rng, self.augment_config)


def _folder_sample(
    source: FolderSource, i: int, rng: np.random.Generator, cfg: AugmentConfig | None
) -> dict[str, torch.Tensor]:
    """Folder frame ``i``: flipped (before ``derive``, so its left/right remap sees the flipped frame), then
    colour and noise; an unreadable frame falls back to the next good one."""
    flip = cfg is not None and rng.random() < cfg.p_flip
    rec = source.record(i, flip)
    if rec is None:
        for j in range(1, len(source) + 1):
            rec = source.record((i + j) % len(source), flip)
            if rec is not None:
                break
    if rec is None:
        raise RuntimeError(f"no readable frame in {source.folder}")
    if cfg is not None:
        rec = augment(rec, AugmentConfig(**{**cfg.__dict__, "p_flip": 0.0}), rng)
    return to_sample(rec)


def _synthetic_sample(
    source: SyntheticSource, index: int, rng: np.random.Generator, cfg: AugmentConfig | None
) -> dict[str, torch.Tensor]:
    """Synthetic frame ``index``, augmented (flip + relabel + remap, colour, noise)."""
    rec = source.record(index)
    if cfg is not None:
        rec = augment(rec, cfg, rng)
    return to_sample(rec)


class MixedDataset(torch.utils.data.Dataset):
    """A folder's frames and synthetic frames drawn on the fly in one epoch, at a fixed synthetic fraction f.

    Positions are laid out for in-order reading (``ordered = True``: the training loop does not shuffle it):
    a process of a ``world``-process run reads positions ``rank, rank + world, ...``; its p-th position is
    synthetic when ``floor((p + 1)·f) > floor(p·f)``, so each of its batches of B holds ``floor(B·f)`` or
    ``ceil(B·f)`` synthetic frames. The folder frames are shuffled per epoch (seeded by ``seed`` and the
    epoch); the synthetic frames are new every epoch (``synthetic_pool`` > 0 cycles over that many). An epoch
    has ``ceil(n / (1 − f))`` samples for n folder frames, so it shows every folder frame at least once.

    Args:
        folder, synthetic: the sources. fraction: f, 0 < f < 1. world: processes (DDP) reading the epoch.
        pool, augment_config, seed: as :class:`FrameDataset`.
    """

    ordered = True

    def __init__(
        self,
        folder: FolderSource,
        synthetic: SyntheticSource,
        fraction: float,
        world: int = 1,
        pool: int = 0,
        augment_config: AugmentConfig | None = None,
        seed: int = 0,
    ):
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"synthetic fraction must be in (0, 1), got {fraction}")
        self.folder, self.synthetic = folder, synthetic
        self.fraction, self.world = float(fraction), max(int(world), 1)
        self.pool, self.augment_config, self.seed = pool, augment_config, seed
        self.length = math.ceil(len(folder) / (1.0 - self.fraction))
        self.epoch = 0
        self._perm = self._permutation(0)

    def _permutation(self, epoch: int) -> np.ndarray:
        return np.random.default_rng([self.seed, epoch, 1]).permutation(len(self.folder))

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch
        self._perm = self._permutation(epoch)

    def __len__(self) -> int:
        return self.length

    def kind(self, i: int) -> tuple[str, int]:
        """``("synthetic", frame index)`` or ``("folder", frame index)`` of position ``i`` in this epoch."""
        p, rank = divmod(i, self.world)
        n_syn = math.floor(p * self.fraction)
        if math.floor((p + 1) * self.fraction) > n_syn:
            index = self.epoch * self.length + n_syn * self.world + rank
            return "synthetic", index % self.pool if self.pool else index
        j = (p - n_syn) * self.world + rank
        return "folder", int(self._perm[j % len(self.folder)])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, self.epoch, i])
        kind, index = self.kind(i)
        if kind == "synthetic":
            sample = _synthetic_sample(self.synthetic, index, rng, self.augment_config)
        else:
            sample = _folder_sample(self.folder, index, rng, self.augment_config)
        sample["synthetic"] = torch.tensor(kind == "synthetic")
        return sample


def resolve_folder(path: str | Path) -> tuple[Path, Path | None]:
    """A data folder -> (training split folder, its validation folder or None).

    A folder with ``<id>.jpg`` + ``<id>.json`` pairs at its top level is a split (no validation folder is
    guessed); otherwise a SoccerNet-Calibration root with ``train/`` (and optionally ``valid/``).
    """
    root = Path(path)
    if root.is_dir() and not _has_pairs(root) and (root / "train").is_dir():
        valid = root / "valid"
        return root / "train", valid if valid.is_dir() else None
    return root, None


def _has_pairs(folder: Path) -> bool:
    return any(
        p.suffix.lower() in IMAGE_SUFFIXES and p.with_suffix(".json").is_file() for p in folder.iterdir()
    )


def make_source(
    spec: str, config: DataConfig, seed: int, cache: bool, training: bool = False
) -> SyntheticSource | FolderSource:
    """``"synthetic"`` or a folder path (a split, or a root with ``train/``) -> a source at ``config.input_wh``."""
    if spec == "synthetic":
        synth = dict(config.synth)
        if training and config.render_at_input_size:
            synth["image_wh"] = list(config.input_wh)
        return SyntheticSource(seed, config.input_wh, synth, cache=cache)
    return FolderSource(resolve_folder(spec)[0], config.input_wh, cache_images=cache)


def make_train_dataset(
    specs: str | list[str] | tuple[str, ...],
    config: DataConfig,
    augment_config: AugmentConfig | None,
    seed: int = 0,
    world: int = 1,
) -> tuple[FrameDataset | MixedDataset, str | None]:
    """The training dataset of ``--data`` spec(s) and the default validation spec (None = no validation).

    One spec: :class:`FrameDataset` as before (default validation: synthetic frames of ``val_seed`` for
    ``synthetic``, the root's ``valid/`` for a SoccerNet root, none for a split folder). A folder and
    ``synthetic``: :class:`MixedDataset` (default validation: the root's ``valid/`` if any, else synthetic).
    Raises ValueError for other combinations.
    """
    items = [specs] if isinstance(specs, str) else list(specs)
    if len(items) == 1:
        spec = items[0]
        source = make_source(
            spec, config, config.synthetic_seed, cache=config.synthetic_pool > 0, training=True
        )
        ds = FrameDataset(source, config.frames_per_epoch, config.synthetic_pool, augment_config, seed)
        if spec == "synthetic":
            return ds, "synthetic"
        valid = resolve_folder(spec)[1]
        return ds, None if valid is None else str(valid)
    folders = [s for s in items if s != "synthetic"]
    if len(items) != 2 or len(folders) != 1:
        raise ValueError(f"--data takes one folder, 'synthetic', or one folder and 'synthetic'; got {items}")
    folder = make_source(folders[0], config, config.synthetic_seed, cache=False, training=True)
    synthetic = make_source(
        "synthetic", config, config.synthetic_seed, cache=config.synthetic_pool > 0, training=True
    )
    assert isinstance(folder, FolderSource) and isinstance(synthetic, SyntheticSource)
    mixed = MixedDataset(
        folder, synthetic, config.synthetic_fraction, world, config.synthetic_pool, augment_config, seed
    )
    valid = resolve_folder(folders[0])[1]
    return mixed, "synthetic" if valid is None else str(valid)
