"""A line head on a trained keypoint model's frozen backbone: keypoints and lines from one forward pass.

The backbone stays as it is (the keypoint model's outputs are bit-identical with and without the head), so its
branch features are computed once per augmented training frame and cached (fp16, ~0.5 MB a frame at 480x270),
and the head (:class:`pitchcal.models.heads.LineHead`, ~0.1 M parameters) trains for many passes over them: on
two CPU cores a few thousand steps take minutes, where training a whole line model takes hours. Targets are the
ridge codec's (:class:`pitchcal.models.heatmaps.LineRidgeCodec`) from each frame's visible line segments (synthetic
frames: the renderer's; imported real frames: their fitted cameras').

Files of a run folder: ``features_<k>.npz`` (the cache, one per chunk of frames), ``history.jsonl`` (loss and
validation per evaluation), ``model.safetensors`` (the keypoint model with its line head, fp32; ship it with
``pitchcal export-weights``).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from pitchcal._io import atomic_path
from pitchcal.models.checkpoint import load_model, save_weights
from pitchcal.models.heads import KeypointModel, ModelConfig, line_head_grid
from pitchcal.models.heatmaps import CodecConfig, LineRidgeCodec
from pitchcal.pitch import NUM_LINES
from pitchcal.train.data import AugmentConfig, DataConfig, FrameDataset, make_source, make_train_dataset
from pitchcal.typed_config import from_dict

log = logging.getLogger(__name__)

__all__ = ["LineHeadConfig", "cache_features", "evaluate_line_head", "load_line_head_config", "train_line_head"]

BRANCHES = ("b0", "b1", "b2", "b3")
CACHE_KEYS = (*BRANCHES, "lines", "known")
"""The arrays of a feature cache file: the four branches (fp16) and each frame's line labels."""


@dataclass(frozen=True)
class LineHeadConfig:
    """How the line head is trained.

    Attributes:
        channels: the head's width. codec: the ridge codec (``scheme: ridge``; stride 4, sigma in cells).
        data, augment: the frames (as ``pitchcal train``; a folder and ``synthetic`` mix).
        frames: augmented training frames to cache (each a fresh augmentation; a folder's frames recur).
        val: a folder of held-out frames for the validation figures (None = none).
        batch_size, lr, lr_drop_at, lr_drop: Adam; the learning rate is multiplied by ``lr_drop`` at each
            fraction of ``steps`` in ``lr_drop_at``.
        steps: head training steps. positive_weight: the per-cell BCE weight of ridge cells (a ridge covers
            ~2% of the cells). presence_weight: weight of the presence BCE.
        eval_every: steps between validations. threads: torch threads. seed: frames and batches.
    """

    channels: int = 32
    codec: CodecConfig = field(default_factory=lambda: CodecConfig(stride=4, sigma=1.0, scheme="ridge"))
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    frames: int = 900
    val: str | None = None
    batch_size: int = 16
    lr: float = 2e-3
    lr_drop_at: tuple[float, ...] = (0.6, 0.85)
    lr_drop: float = 0.25
    steps: int = 2000
    positive_weight: float = 20.0
    presence_weight: float = 0.1
    eval_every: int = 250
    threads: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.codec.scheme != "ridge":
            raise ValueError(f"the line head decodes ridges: codec.scheme must be 'ridge', got {self.codec.scheme!r}")
        if self.frames < 1 or self.steps < 1 or self.batch_size < 1 or self.channels < 1:
            raise ValueError("frames, steps, batch_size and channels must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain JSON/YAML values (nested configs as mappings, tuples as lists)."""
        return json.loads(json.dumps(asdict(self)))


def load_line_head_config(path: str | Path | None) -> LineHeadConfig:
    """A YAML config (None = the defaults); unknown keys and wrong types are a ValueError naming the key."""
    import yaml

    raw = yaml.safe_load(Path(path).read_text()) if path is not None else {}
    if raw is not None and not isinstance(raw, Mapping):
        raise ValueError(f"{path}: the config must be a mapping")
    return from_dict(LineHeadConfig, raw or {})


def _features(model: KeypointModel, image: torch.Tensor) -> list[np.ndarray]:
    with torch.inference_mode():
        return [b[0].half().numpy() for b in model.line_features(image[None])]


def cache_features(
    model: KeypointModel,
    frames: Iterator[dict[str, torch.Tensor]],
    count: int,
    path: Path,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """The backbone branches of ``count`` frames (fp16) with their line labels, in one ``.npz`` (atomic)."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in CACHE_KEYS}
    for i, sample in zip(range(count), frames, strict=False):
        for k, b in zip(BRANCHES, _features(model, sample["image"]), strict=True):
            out[k].append(b)
        out["lines"].append(sample["lines"].numpy())
        out["known"].append(sample["lines_known"].numpy())
        if progress is not None:
            progress(i + 1)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, **{k: np.stack(v) for k, v in out.items()})
    return path


def _load_cache(paths: list[Path]) -> dict[str, np.ndarray]:
    parts = [np.load(p) for p in paths]
    return {k: np.concatenate([d[k] for d in parts]) for k in CACHE_KEYS}


def _batch(cache: dict[str, np.ndarray], idx: np.ndarray) -> list[torch.Tensor]:
    return [torch.from_numpy(cache[k][idx]).float() for k in BRANCHES]


def evaluate_line_head(
    model: KeypointModel,
    codec: LineRidgeCodec,
    cache: dict[str, np.ndarray],
    input_wh: tuple[int, int],
    min_confidence: float = 0.5,
) -> dict[str, float]:
    """Decoded lines against the true segments of cached frames: true/false positives, misses, and the
    distance (input px) of each true segment's extremities to the decoded line (the larger of the two)."""
    assert model.line_head is not None
    size, h, w = line_head_grid((input_wh[1], input_wh[0]))
    model.eval()
    errors: list[float] = []
    tp = fp = fn = 0
    n = len(cache["lines"])
    with torch.inference_mode():
        for s in range(0, n, 16):
            idx = np.arange(s, min(s + 16, n))
            out = model.line_head(_batch(cache, idx), size, h, w)
            dec = codec.decode(out.heatmaps, out.presence_logits)
            conf, lines = dec["confidence"], dec["lines"]
            for b, i in enumerate(idx):
                for k in range(NUM_LINES):
                    if not cache["known"][i, k]:
                        continue
                    true = cache["lines"][i, k]
                    present = bool(np.isfinite(true).all())
                    if conf[b, k] >= min_confidence and np.isfinite(lines[b, k]).all():
                        if present:
                            tp += 1
                            errors.append(float(np.abs(true @ lines[b, k, :2] + lines[b, k, 2]).max()))
                        else:
                            fp += 1
                    elif present:
                        fn += 1
    e = np.array(errors) if errors else np.array([np.nan])
    return {
        "true_positives": tp,
        "false_positives": fp,
        "missed": fn,
        "median_px": float(np.median(e)),
        "p90_px": float(np.percentile(e, 90)),
        "within_2px": float(np.mean(e < 2.0)),
    }


def _targets(codec: LineRidgeCodec, cache: dict[str, np.ndarray], input_wh: tuple[int, int]) -> dict[str, torch.Tensor]:
    """The codec's targets of every cached frame (ridge maps kept in fp16), encoded in slices to bound memory."""
    parts = []
    for s in range(0, len(cache["lines"]), 64):
        e = codec.encode(cache["lines"][s : s + 64], input_wh, cache["known"][s : s + 64])
        parts.append({**e, "heatmaps": e["heatmaps"].half()})
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


def _loss(
    logits: tuple[torch.Tensor, torch.Tensor], target: dict[str, torch.Tensor], config: LineHeadConfig
) -> torch.Tensor:
    ridge, presence = logits
    heat, weights = target["heatmaps"], target["weights"]
    bce = F.binary_cross_entropy_with_logits(ridge, heat, reduction="none") * (1 + config.positive_weight * heat)
    norm = weights.sum().clamp_min(1.0)
    ridge_loss = (bce.mean(dim=(2, 3)) * weights).sum() / norm
    pres = F.binary_cross_entropy_with_logits(presence, target["presence"], reduction="none")
    return ridge_loss + config.presence_weight * (pres * weights).sum() / norm


def _frames(specs: list[str], config: LineHeadConfig, seed: int) -> Iterator[dict[str, torch.Tensor]]:
    """Augmented training frames, epoch after epoch (fresh augmentations and synthetic frames each epoch)."""
    ds, _ = make_train_dataset(specs, config.data, config.augment, seed=seed)
    epoch = 0
    while True:
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            yield ds[i]
        epoch += 1


def _val_frames(config: LineHeadConfig) -> tuple[Iterator[dict[str, torch.Tensor]], int]:
    assert config.val is not None
    ds = FrameDataset(make_source(config.val, config.data, 0, cache=False), 0, 0, None, 0)
    return (ds[i] for i in range(len(ds))), len(ds)


def train_line_head(
    keypoint_weights: Path,
    specs: list[str],
    out: Path,
    config: LineHeadConfig = LineHeadConfig(),
    progress: Callable[[str, int, int], None] | None = None,
) -> Path:
    """Cache the frozen backbone's features (resuming a partly made cache), train the head, and write
    ``out/model.safetensors``: the keypoint model of ``keypoint_weights`` plus the head. Returns that path.

    One function of ~90 lines on purpose: the steps share the model, the cache, the optimiser and the progress
    bar in one run, and each is a few lines; split, they would pass all of it around."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    out.mkdir(parents=True, exist_ok=True)
    base, kcodec, meta = load_model(keypoint_weights, "cpu")
    if not isinstance(base, KeypointModel):
        raise ValueError(f"{keypoint_weights} is not a keypoint model")
    input_wh = tuple(int(v) for v in (meta.get("input_wh") or config.data.input_wh))
    assert len(input_wh) == 2
    mcfg = ModelConfig(**{**base.config.to_dict(), "line_head_channels": config.channels})
    model = KeypointModel(mcfg)
    missing = model.load_state_dict(base.state_dict(), strict=False).missing_keys
    if any(not k.startswith("line_head.") for k in missing):
        raise ValueError(f"keypoint weights lack {missing}")
    assert model.line_head is not None
    model.eval()
    codec = LineRidgeCodec(config.codec)

    # 1. the cache, in chunks (a run stopped while caching resumes at the next chunk)
    chunk = 100
    paths = []
    frames = _frames(specs, config, config.seed)
    for k in range(math.ceil(config.frames / chunk)):
        n = min(chunk, config.frames - k * chunk)
        p = out / f"features_{k:03d}.npz"
        if p.is_file():
            for _ in range(n):  # keep the frame stream where a fresh run would have it
                next(frames)
        else:
            cache_features(model, frames, n, p, (lambda i, k=k: progress("features", k * chunk + i, config.frames))
                           if progress else None)  # fmt: skip
        paths.append(p)
    cache = _load_cache(paths)
    val_cache = None
    if config.val is not None:
        vp = out / "features_valid.npz"
        if not vp.is_file():
            vframes, vn = _val_frames(config)
            cache_features(model, vframes, vn, vp)
        val_cache = _load_cache([vp])
    targets = _targets(codec, cache, input_wh)  # type: ignore[arg-type]
    heat16 = targets["heatmaps"]

    # 2. the head, on the cached features
    head = model.line_head
    head.train()
    opt = torch.optim.Adam(head.parameters(), lr=config.lr)
    size, h, w = line_head_grid((input_wh[1], input_wh[0]))
    rng = np.random.default_rng(config.seed)
    n = len(cache["lines"])
    history = out / "history.jsonl"
    t0 = time.perf_counter()
    drops = sorted(int(f * config.steps) for f in config.lr_drop_at)
    for step in range(1, config.steps + 1):
        if step in drops:
            for g in opt.param_groups:
                g["lr"] *= config.lr_drop
        idx = np.sort(rng.choice(n, min(config.batch_size, n), replace=False))
        target = {"heatmaps": heat16[idx].float(), "presence": targets["presence"][idx],
                  "weights": targets["weights"][idx]}  # fmt: skip
        loss = _loss(head.logits(_batch(cache, idx), size, h, w), target, config)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if progress is not None:
            progress("steps", step, config.steps)
        if step % config.eval_every == 0 or step == config.steps:
            rec: dict[str, Any] = {"step": step, "minutes": (time.perf_counter() - t0) / 60, "loss": float(loss.detach())}
            if val_cache is not None:
                rec["valid"] = evaluate_line_head(model, codec, val_cache, input_wh)  # type: ignore[arg-type]
                head.train()
            with history.open("a") as f:
                f.write(json.dumps(rec) + "\n")
            log.info("%s", rec)
    model.eval()
    meta_out = {
        **{k: v for k, v in meta.items() if k not in ("config", "epoch", "val")},
        "model": mcfg.to_dict(),
        "codec": kcodec.to_dict(),
        "line_codec": codec.config.to_dict(),
        "input_wh": list(input_wh),
        "line_head": {"config": config.to_dict(), "keypoint_weights": str(keypoint_weights), "frames": n},
    }
    dst = out / "model.safetensors"
    save_weights(dst, model, meta_out)
    return dst
