"""The counters of a training run and its ``state.pt``, which ``--resume`` reads back.

``state.pt`` holds the optimizer and scheduler states and :class:`TrainState`'s counters as a plain dict (as
since the first version, so runs of every version resume); the last weights come from ``last.safetensors``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pitchcal.train.distributed import DistInfo

logger = logging.getLogger(__name__)

__all__ = ["TrainState", "resume_state", "state_bytes"]


@dataclass
class TrainState:
    """The counters of a run: saved as ``state.pt``'s ``counters`` after every epoch, read back by ``--resume``.

    Attributes:
        stage: index into ``TrainConfig.stages`` (``len(stages)``: done). stage_epoch: epochs done in the stage.
        epoch, step: epochs and optimizer steps done in the run.
        best: the best selection value so far (``TrainConfig.select``; lower is better): ``best.safetensors``.
        stale: epochs since the stage's monitored loss last improved (early stop). best_stage_loss: that loss.
        elapsed, stage_elapsed: seconds of the run and of the stage, summed over every resume.
    """

    stage: int = 0
    stage_epoch: int = 0
    epoch: int = 0
    best: float = math.inf
    stale: int = 0
    best_stage_loss: float = math.inf
    elapsed: float = 0.0
    step: int = 0
    stage_elapsed: float = 0.0

    @classmethod
    def from_counters(cls, counters: Mapping[str, Any]) -> TrainState:
        """The counters of a ``state.pt`` (any version: a missing one keeps its default)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(counters) - names
        if unknown:
            raise ValueError(f"state.pt has unknown counters {sorted(unknown)}")
        return cls(**dict(counters))

    def to_counters(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def next_stage(self) -> None:
        self.stage += 1
        self.stage_epoch, self.stale, self.best_stage_loss, self.stage_elapsed = 0, 0, math.inf, 0.0


def resume_state(model: torch.nn.Module, out: Path, resume: bool, dist: DistInfo) -> tuple[TrainState, Any, Any]:
    """(counters, optimizer state, scheduler state) of the run in ``out`` when resuming one, with its last
    weights loaded into ``model``; fresh counters otherwise."""
    state_path = out / "state.pt"
    if not (resume and state_path.is_file()):
        return TrainState(), None, None
    saved = torch.load(state_path, map_location="cpu", weights_only=False)
    from safetensors.torch import load_file

    model.load_state_dict(load_file(str(out / "last.safetensors")))
    state = TrainState.from_counters(saved["counters"])
    if dist.main:
        logger.info("resumed at epoch %d (stage %d, step %d)", state.epoch, state.stage, state.step)
    return state, saved["optimizer"], saved["scheduler"]


def state_bytes(optimizer: Any, scheduler: Any, state: TrainState) -> bytes:
    """``state.pt``: the optimizer and scheduler states and the counters (a plain dict, as since the first
    version, so that runs of every version resume)."""
    import io

    buf = io.BytesIO()
    torch.save(
        {
            "optimizer": optimizer.state_dict() if optimizer else None,
            "scheduler": scheduler.state_dict() if scheduler else None,
            "counters": state.to_counters(),
        },
        buf,
    )
    return buf.getvalue()
