"""Options shared by the commands that run the models (calibrate, submit, video): help texts and the one place a
Calibrator is built from them, with a one-line error for a bad weights file or a missing extra. A ``[`` in a help
text is escaped (``\\[train]``): the help is rich markup, which would drop ``[train]`` as a tag."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from pitchcal.cli.app import fail

FLIP_TEST_HELP = (
    "Average the models' output with the mirrored image's, on the images --flip-below selects (more accurate)."
)
FLIP_BELOW_HELP = (
    "The flip test runs on the images whose camera from the image alone has an image confidence below this "
    "(0.9: 7-24% of the image sets measured, 13-53% of broadcast video frames, for the flip test's accuracy; "
    "and those without a camera, unless too few keypoints were found for one); 1: every image (2x model time)."
)
BACKEND_HELP = (
    r"Model runtime: onnx (ONNX Runtime, CPU; the default model ships as ONNX), torch (needs pitchcal\[train]; CPU "
    "or CUDA) or auto (onnx on the CPU, torch on CUDA)."
)
PRECISION_HELP = (
    "auto (the default: fp32 on the CPU, fp16 on CUDA), fp32, int8 (the shipped statically quantised model: "
    "faster where the CPU has int8 dot products, PCK@5 -0.008 on held-out real frames) or fp16 (torch on CUDA)."
)
BATCH_HELP = "Images per model batch (32-128 on a GPU)."
WORKERS_HELP = (
    "Local: calibration workers, with image decoding and the model of the next batches overlapping them "
    "(default 1: calibration in a thread of this process; more: processes; the same files either way). "
    "Ray: workers (default: one per CPU)."
)
ENGINE_HELP = r"local (this process) or ray (one task per batch on Ray workers; needs pitchcal\[ray])."
ADDRESS_HELP = "The Ray cluster (ray://HOST:10001 or HOST:6379; default: start a local Ray on this machine)."
MIN_CONFIDENCE_HELP = "Write no camera whose confidence is below this (reported as LOW_CONFIDENCE)."
REFINE_IMAGE_HELP = (
    "Refine each camera against the image's own marking pixels (kept only when the alignment improves and the "
    "keypoints still agree; before/after alignment in results.jsonl)."
)
WEIGHTS_KEYPOINTS_HELP = "Keypoint model: safetensors or an exported .onnx (default: the embedded model)."
DEVICE_HELP = r"cpu or cuda (cuda needs pitchcal\[train]; fp16 there)."


def check_engine(engine: str, address: str | None) -> None:
    """A bad ``--engine``, ``--address`` without Ray, or Ray not installed: one ``error:`` line, exit 2."""
    from pitchcal.run import ENGINES, EngineError, require_ray

    if engine not in ENGINES:
        fail(f"--engine {engine}: expected one of {', '.join(ENGINES)}")
    if address and engine != "ray":
        fail("--address is the Ray cluster's: it needs --engine ray")
    if engine == "ray":
        try:
            require_ray()
        except EngineError as e:
            fail(str(e))


def folder_threads(images: int, batch: int, workers: int | None = None, engine: str = "local") -> int | None:
    """The model's intra-op threads for a folder run (:func:`pitchcal.run.pipelined_model_threads`) where it
    pipelines several model batches in this process, else None (the default: one batch, worker processes or Ray)."""
    from pitchcal.run import pipelined_model_threads

    return pipelined_model_threads() if images > batch and (workers or 1) <= 1 and engine == "local" else None


def build_calibrator(
    weights_keypoints: Path | None,
    weights_lines: Path | None,
    device: str,
    flip_test: bool = True,
    refine_image: bool = True,
    min_confidence: float = 0.0,
    backend: str = "auto",
    batch_size: int | None = None,
    use_lines: bool = True,
    precision: str = "auto",
    flip_below: float = 0.9,
    threads: int | None = None,
) -> Any:
    """The Calibrator of a command's options; a bad weights file or a missing extra is one line and exit 1, a
    bad ``--backend`` / ``--precision`` exit 2. ``threads``: the model's intra-op threads (None: the default)."""
    from pitchcal.pipeline import Calibrator, WeightsError

    try:
        return Calibrator(
            weights_keypoints=weights_keypoints,
            weights_lines=weights_lines,
            device=device,
            flip_test=flip_test,
            flip_below=flip_below,
            refine_image=refine_image,
            min_confidence=min_confidence,
            backend=backend,
            batch_size=batch_size,
            use_lines=use_lines,
            precision=precision,
            threads=threads,
        )
    except WeightsError as e:
        fail(str(e), 1)
    except ValueError as e:  # a bad --backend or --precision
        fail(str(e))


def require_torch(command: str) -> None:
    """Commands that train or export need torch: without it, one line naming the extra and exit 1."""
    try:
        import torch  # noqa: F401
    except ImportError:
        typer.echo(
            f"error: `pitchcal {command}` needs torch, which is not installed: pip install 'pitchcal[train]' "
            "(inference needs only the core install)",
            err=True,
        )
        raise typer.Exit(1) from None
