"""``pitchcal train-line-head``: a line head on a trained keypoint model's frozen backbone (torch inside)."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from pathlib import Path

import typer

from pitchcal._io import atomic_write
from pitchcal.cli.app import app, fail, hold_output
from pitchcal.cli.options import require_torch
from pitchcal.run import rate_progress


@app.command("train-line-head")
def train_line_head_command(
    keypoints: str = typer.Option(
        "default",
        "--keypoints",
        help="The keypoint model whose backbone the head rides on: a pitchcal .safetensors or 'default'.",
    ),
    data: list[str] = typer.Option(
        ...,
        "--data",
        help="Training frames as `pitchcal train --data`: a folder, 'synthetic', or a folder and 'synthetic'.",
    ),
    out: Path = typer.Option(
        ..., "--out", help="Run folder: the feature cache, history.jsonl, model.safetensors (resumes its cache)."
    ),
    config: Path = typer.Option(None, "--config", help="YAML config (unknown keys are errors); default: built-in."),
    steps: int = typer.Option(None, "--steps", min=1, help="Head training steps (overrides the config's)."),
    frames: int = typer.Option(None, "--frames", min=1, help="Frames to cache (overrides the config's)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Train a line head (ridge maps of the 23 lines) on the frozen backbone of a keypoint model: its features are
    cached once per augmented frame and the head trains on them, so it fits in minutes on a CPU. Writes
    RUN_DIR/model.safetensors, the keypoint model plus the head (keypoints unchanged, lines from the same
    pass); ship it with `pitchcal export-weights RUN_DIR/model.safetensors F`."""
    require_torch("train-line-head")
    import dataclasses

    import yaml

    from pitchcal.pipeline import default_weights
    from pitchcal.train.line_head import load_line_head_config, train_line_head

    weights = default_weights("keypoints") if keypoints == "default" else Path(keypoints)
    if weights is None or not Path(weights).is_file():
        fail(f"--keypoints {keypoints}: no such weights file")
    if config is not None and not config.is_file():
        fail(f"--config {config}: no such file")
    try:
        cfg = load_line_head_config(config)
        cfg = dataclasses.replace(
            cfg, steps=steps if steps is not None else cfg.steps, frames=frames if frames is not None else cfg.frames
        )
    except (OSError, ValueError, TypeError, yaml.YAMLError) as exc:
        fail(f"bad config: {' '.join(str(exc).split())}")
    hold_output(out)
    atomic_write(out / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    log = logging.getLogger("pitchcal.train")
    log.setLevel(logging.INFO)
    handler = logging.FileHandler(out / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    log.addHandler(handler)
    try:
        with _Bars(progress) as bars:
            dst = train_line_head(Path(weights), data, out, cfg, bars.update)
    except (FileNotFoundError, ValueError) as exc:
        fail(str(exc))
    finally:
        log.removeHandler(handler)
        handler.close()
    typer.echo(f"wrote {dst}")


class _Bars:
    """The project's rate progress bar (:func:`pitchcal.run.rate_progress`), one phase after the other (caching
    features, then training steps)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.phase: str | None = None
        self.stack = contextlib.ExitStack()
        self.bar: Callable[[int, int | None], None] | None = None

    def __enter__(self) -> _Bars:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stack.close()

    def update(self, phase: str, done: int, total: int) -> None:
        if phase != self.phase:
            self.stack.close()
            self.stack = contextlib.ExitStack()
            unit = "frames" if phase == "features" else "steps"
            self.bar = self.stack.enter_context(rate_progress(phase, unit, quiet=not self.enabled))
            self.phase = phase
        assert self.bar is not None
        self.bar(done, total)
