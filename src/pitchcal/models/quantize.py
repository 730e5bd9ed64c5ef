"""int8 models: ONNX Runtime static quantisation (QDQ, per channel) of an exported heatmap model.

The activations' ranges are calibrated on frames of the kind the model meets: synthetic frames (their own
renderer, any number) and real broadcast frames of the training clips only (``real-kp32``'s clips that
:func:`pitchcal.datasets.kp32.valid_clip` does not hold out), so the held-out real-frame figures measure the int8 model as
they measure the fp32 one. ``make models`` runs :func:`main`. Needs ``onnx`` and ``onnxruntime``
(``pitchcal[train]``).
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

__all__ = ["calibration_images", "quantize_int8"]


def _real_training_frames(root: Path, limit: int) -> list[Path]:
    from pitchcal.datasets.kp32 import clip_of, valid_clip

    paths = sorted(p for p in root.rglob("*.jpg") if not valid_clip(clip_of(p.name)))
    step = max(1, len(paths) // max(1, limit))
    return paths[::step][:limit]


def calibration_images(real_root: Path | None, n_synthetic: int = 32, n_real: int = 32, seed: int = 1234) -> list[np.ndarray]:
    """BGR frames to calibrate on: ``n_synthetic`` rendered frames and up to ``n_real`` real training frames."""
    from pitchcal.pipeline.images import read_image
    from pitchcal.synth.frames import render_frame

    images = [render_frame(seed, i).image for i in range(n_synthetic)]
    if real_root is not None and real_root.is_dir():
        for p in _real_training_frames(real_root, n_real):
            try:
                images.append(read_image(p))
            except ValueError:
                continue
    return images


class _Reader:
    """onnxruntime's CalibrationDataReader protocol over model inputs, one frame a batch."""

    def __init__(self, batches: Sequence[np.ndarray]) -> None:
        self._it: Iterator[np.ndarray] = iter(batches)

    def get_next(self) -> dict[str, np.ndarray] | None:
        x = next(self._it, None)
        return None if x is None else {"image": x}

    def rewind(self) -> None:  # pragma: no cover - called by some calibrators only
        raise NotImplementedError


def quantize_int8(
    fp32: Path, out: Path, images: Sequence[np.ndarray], op_types: Sequence[str] = ("Conv",),
    exclude_last: int = 1, method: str = "Percentile",
) -> Path:
    """An exported fp32 model -> its int8 QDQ model (weights per channel, activations per tensor), calibrated on
    ``images`` (BGR, any size); the pitchcal metadata is kept. Written atomically.

    Only the convolutions are quantised (the bulk of the time), and not the last ``exclude_last`` of them in the
    pre-processed graph's order. The heatmap logits, which the softmax turns into the peaks' sub-pixel shape, stay
    float in any case: the head's 1x1 convolutions are matrix products (``pitchcal.models.heads.conv1x1``), not
    ``Conv`` nodes, so the one convolution left out by default is a stage-4 fuse convolution of the backbone, as
    in the shipped int8 file. The default calibration, the
    99.999th percentile of each activation, against MinMax and Entropy on 16 held-out real and synthetic frames:
    median keypoint shift from fp32 0.48 px (p90 2.3) at 960 wide, against 0.62 (2.8) for both others."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from pitchcal.pipeline.detector import model_input
    from pitchcal.pipeline.networks import META_KEY

    proto = onnx.load(str(fp32))
    meta = {p.key: p.value for p in proto.metadata_props}
    import json

    wh = tuple(json.loads(meta[META_KEY]).get("input_wh") or (480, 270))
    batches = [model_input([im], (int(wh[0]), int(wh[1]))) for im in images]
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
        q = Path(tmp) / "q.onnx"
        convs = [n.name for n in onnx.load(str(pre)).graph.node if n.op_type == "Conv"]
        quantize_static(
            str(pre), str(q), _Reader(batches), quant_format=QuantFormat.QDQ, per_channel=True,
            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
            calibrate_method=getattr(CalibrationMethod, method), op_types_to_quantize=list(op_types),
            nodes_to_exclude=convs[len(convs) - exclude_last:] if exclude_last else [],
        )  # fmt: skip
        qp = onnx.load(str(q))
        del qp.metadata_props[:]
        for k, v in meta.items():
            entry = qp.metadata_props.add()
            entry.key, entry.value = k, v
        final = Path(tmp) / "final.onnx"
        onnx.save(qp, str(final))
        final.replace(out)
    return out


def main(argv: list[str] | None = None) -> None:
    """``make models``: the shipped ONNX exports of the embedded default (fp32 and int8, and fp32 for tall frames)."""
    from pitchcal.models.onnx_backend import export_onnx
    from pitchcal.pipeline.networks import TALL_INPUT_WH, default_weights

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--real", type=Path, default=Path("../shared/data/real-kp32"),
                    help="real-kp32 root; its training clips calibrate the int8 ranges")  # fmt: skip
    ap.add_argument("--synthetic", type=int, default=32, help="synthetic calibration frames")
    ap.add_argument("--n-real", type=int, default=32, help="real calibration frames (training clips only)")
    args = ap.parse_args(argv)
    weights = default_weights("keypoints")
    if weights is None:
        raise SystemExit("no embedded default keypoint weights")
    fp32 = export_onnx(weights, weights.with_suffix(".onnx"))
    tall = export_onnx(weights, weights.with_suffix(".tall.onnx"), input_wh=TALL_INPUT_WH)
    images = calibration_images(args.real, args.synthetic, args.n_real)
    int8 = quantize_int8(fp32, weights.with_suffix(".int8.onnx"), images)
    sizes = ", ".join(f"{p} ({p.stat().st_size / 1e6:.1f} MB)" for p in (fp32, tall, int8))
    print(f"{sizes}, calibrated on {len(images)} frames")


if __name__ == "__main__":
    main()
