"""The log of a training run: ``pitchcal.train`` into ``RUN_DIR/train.log`` (rank 0 of a torchrun), and onto the
console when no progress bar shows the run."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path

__all__ = ["has_stream_handler", "run_log"]


@contextlib.contextmanager
def run_log(out: Path, progress: bool, rank: int) -> Iterator[None]:
    """The ``pitchcal.train`` log into ``out/train.log`` (rank 0 only) and, without the progress bar, onto the
    console, for the time of a run."""
    log = logging.getLogger("pitchcal.train")
    log.setLevel(logging.INFO)
    handler: logging.Handler = logging.FileHandler(out / "train.log") if rank == 0 else logging.NullHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    log.addHandler(handler)
    console: logging.Handler | None = None
    if not progress and rank == 0 and not has_stream_handler():  # progress lines instead of the bar
        console = logging.StreamHandler()
        console.setFormatter(logging.Formatter("%(message)s"))
        log.addHandler(console)
    try:
        yield
    finally:
        log.removeHandler(handler)
        handler.close()
        if console is not None:
            log.removeHandler(console)


def has_stream_handler() -> bool:
    """Whether the root logger already prints to a terminal stream (then the INFO lines reach it)."""
    return any(
        type(h) is logging.StreamHandler and h.level <= logging.INFO for h in logging.getLogger().handlers
    )
