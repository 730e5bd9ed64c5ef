"""The training loop of the keypoint and line models (``pitchcal train``).

One run = a resolved :class:`TrainConfig` (YAML, unknown keys rejected) written to ``RUN_DIR/config.yaml``,
stages run in order (keypoints: MSE, then Adaptive Wing fine-tuning, as the paper), each with Adam,
ReduceLROnPlateau on the validation loss and early stopping. Validation runs every epoch (keypoint L2 in source
pixels, precision/recall at a confidence threshold; lines: endpoint error and presence precision/recall).

Files in ``RUN_DIR`` (all written atomically): ``config.yaml``; ``last.safetensors`` / ``best.safetensors``
(weights + configs embedded, :mod:`pitchcal.models.checkpoint`); ``state.pt`` (optimizer, scheduler and
counters for ``--resume``); ``history.jsonl`` (one line per epoch); ``train.log``.

DDP: under ``torchrun`` (``WORLD_SIZE`` > 1) each process takes every WORLD_SIZE-th sample; rank 0 validates,
broadcasts the metric (so every process takes the same schedule and stop decisions) and writes the files.

The run's pieces live in their own modules (:mod:`pitchcal.train.config`, :mod:`pitchcal.train.runner`,
:mod:`pitchcal.train.validation`, :mod:`pitchcal.train.run_state`, :mod:`pitchcal.train.model_init`,
:mod:`pitchcal.train.distributed`); this module runs the stages and epochs and writes the run files, and
re-exports the public names of those modules.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml

from pitchcal._io import atomic_write
from pitchcal.models.checkpoint import save_weights
from pitchcal.run import rate_progress
from pitchcal.train.config import TrainConfig, TrainStageConfig, config_from_dict, config_to_dict, load_config
from pitchcal.train.data import make_train_dataset
from pitchcal.train.distributed import DistInfo, broadcast, init_dist
from pitchcal.train.model_init import build_run_model
from pitchcal.train.run_state import TrainState, resume_state, state_bytes
from pitchcal.train.runner import Runner, amp_enabled, collate
from pitchcal.train.validation import camera_score, match_metrics, selection_value, validate, validation_data

logger = logging.getLogger(__name__)

__all__ = [
    "TrainConfig",
    "TrainStageConfig",
    "Runner",
    "TrainState",
    "camera_score",
    "collate",
    "config_from_dict",
    "load_config",
    "match_metrics",
    "train",
    "validate",
]


@dataclass
class _Run:
    """What a training run holds between its steps (built by :func:`_setup`)."""

    config: TrainConfig
    out: Path
    dist: DistInfo
    runner: Runner
    model: torch.nn.Module
    train_model: torch.nn.Module  # the model, or its DistributedDataParallel wrapper
    train_ds: Any
    val_loader: Any
    val_annotations: list[Mapping[str, Any] | None]
    resolved: dict[str, Any]
    state: TrainState
    summary: dict[str, Any]
    progress: bool
    t_run: float
    opt_state: Any = None  # the optimizer and scheduler of a resumed run, until the first stage takes them
    sched_state: Any = None
    t_log: float = field(default_factory=time.monotonic)

    def capped(self) -> bool:
        """The run-wide step / epoch caps are reached."""
        c, st = self.config, self.state
        return (c.max_steps > 0 and st.step >= c.max_steps) or (c.epochs > 0 and st.epoch >= c.epochs)


def train(
    config: TrainConfig,
    data: str | list[str] | tuple[str, ...],
    out_dir: str | Path,
    *,
    val: str | None = None,
    resume: bool = False,
    device: str = "cpu",
    backbone_weights: str | Path | None = None,
    init_weights: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) a training run; returns the summary (also ``RUN_DIR/summary.json``).

    Each stage of ``config.stages`` runs epochs (:func:`_train_epoch`, :func:`_validate_epoch`,
    :func:`_end_epoch`, :func:`_checkpoint`) until it stops early, reaches its epoch or time limit, or the run
    reaches its caps; then the next stage starts with a fresh optimizer at its own learning rate.

    Args:
        data: ``"synthetic"``, a SoccerNet-format split folder or a root with ``train/`` (and ``valid/``), or
            a list of one folder and ``"synthetic"`` (mixed, ``data.synthetic_fraction``;
            :func:`pitchcal.train.data.make_train_dataset`).
        val: ``"synthetic"``, a folder, or None = the default of
            :func:`~pitchcal.train.data.make_train_dataset`: synthetic frames of ``data.val_seed`` when
            synthetic frames are trained on, a root's ``valid/``; a split folder alone gets no validation
            (its sibling is not guessed: pass ``--val``).
    """
    run = _setup(config, data, Path(out_dir), val, resume, device, backbone_weights, init_weights, progress)
    st = run.state
    while st.stage < len(config.stages) and not run.capped():
        stage = config.stages[st.stage]
        optimizer, scheduler = _stage_optimizer(run, stage)
        t_stage = time.monotonic() - st.stage_elapsed
        stop_stage = False
        while not stop_stage and st.stage_epoch < stage.max_epochs:
            if run.capped():
                st.stage = len(config.stages)
                break
            epoch = st.epoch
            train_loss, t_epoch = _train_epoch(run, stage, optimizer)
            metrics = _validate_epoch(run, stage, epoch)
            stop_stage, stop_run = _end_epoch(run, stage, scheduler, metrics, train_loss, t_stage)
            if run.dist.main:
                _checkpoint(run, stage, optimizer, scheduler, epoch, metrics, train_loss, t_epoch)
            if stop_run:
                st.stage = len(config.stages)
                break
        if st.stage < len(config.stages):
            st.next_stage()
    return _finish(run)


def _setup(
    config: TrainConfig,
    data: str | list[str] | tuple[str, ...],
    out: Path,
    val: str | None,
    resume: bool,
    device: str,
    backbone_weights: str | Path | None,
    init_weights: str | Path | None,
    progress: bool,
) -> _Run:
    """Seed, write ``config.yaml``, build (or resume) the model and its counters, the data sets."""
    dev = torch.device(device)
    dist = init_dist(dev)
    if config.threads > 0:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed + dist.rank)
    amp = amp_enabled(config, dev)
    runner = Runner(config, dev, amp)
    resolved = config_to_dict(config)
    if dist.main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "config.yaml", yaml.safe_dump(resolved, sort_keys=False).encode())
        logger.info(
            "run %s: %s on %s, device %s, amp %s, %d process(es)", out, config.task, data, dev, amp, dist.world
        )
    model = build_run_model(config, dev, resume, backbone_weights, init_weights)
    state, opt_state, sched_state = resume_state(model, out, resume, dist)
    train_model: torch.nn.Module = model
    if dist.world > 1:
        train_model = torch.nn.parallel.DistributedDataParallel(model)
    train_ds, default_val = make_train_dataset(data, config.data, config.augment, config.seed, dist.world)
    val_spec = val if val is not None else default_val
    if dist.main:
        logger.info("validation: %s", val_spec or "none")
    val_loader, val_annotations = validation_data(val_spec, config.data) if dist.main else (None, [])
    t_run = time.monotonic() - state.elapsed
    summary: dict[str, Any] = {}
    if resume and (out / "summary.json").is_file():
        summary["best"] = json.loads((out / "summary.json").read_text()).get("best")
    return _Run(config, out, dist, runner, model, train_model, train_ds, val_loader, val_annotations, resolved,
                state, summary, progress, t_run, opt_state, sched_state)  # fmt: skip


def _stage_optimizer(run: _Run, stage: TrainStageConfig) -> tuple[Any, Any]:
    """A stage's Adam at its learning rate and its plateau scheduler; a resumed run's saved states go into the
    first stage it runs."""
    optimizer = torch.optim.Adam(run.model.parameters(), lr=stage.lr)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, mode="min", factor=stage.plateau_factor, patience=stage.plateau_patience
    )
    if run.opt_state is not None:
        optimizer.load_state_dict(run.opt_state)
        scheduler.load_state_dict(run.sched_state)
        run.opt_state = run.sched_state = None
    return optimizer, scheduler


def _epoch_loader(run: _Run, epoch: int) -> Any:
    """This process's share of the epoch's frames, shuffled by (seed, epoch), in batches."""
    ds, dist, d = run.train_ds, run.dist, run.config.data
    ds.set_epoch(epoch)
    indices = list(range(dist.rank, len(ds), dist.world))
    sampler: Any = (
        indices  # a mixed dataset lays its epoch out for in-order reading (per-batch ratio)
        if getattr(ds, "ordered", False)
        else torch.utils.data.SubsetRandomSampler(
            indices, generator=torch.Generator().manual_seed(run.config.seed * 7919 + epoch)
        )
    )
    return torch.utils.data.DataLoader(
        ds, batch_size=d.batch_size, sampler=sampler, collate_fn=collate, drop_last=len(indices) >= d.batch_size
    )


def _train_epoch(run: _Run, stage: TrainStageConfig, optimizer: Any) -> tuple[float, float]:
    """One epoch of optimizer steps (up to ``max_steps``) with progress lines.

    Returns:
        (the epoch's mean training loss, when its first step started: ``time.monotonic()``).
    """
    config, st, epoch = run.config, run.state, run.state.epoch
    loader = _epoch_loader(run, epoch)
    t_epoch = time.monotonic()
    running, n_batches = 0.0, 0
    quiet = not (run.progress and run.dist.main)
    with rate_progress(f"epoch {epoch} {stage.loss}", "steps", quiet, len(loader), fields={"loss": ".5f"}) as bar:
        for batch in loader:
            outputs = run.runner.forward(run.train_model, batch)
            loss = run.runner.loss(outputs, run.runner.targets(batch, stage.target), stage.loss)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            st.step += 1
            running += float(loss.detach())
            n_batches += 1
            bar.advance(loss=running / n_batches)
            now = time.monotonic()
            due = (config.log_every > 0 and st.step % config.log_every == 0) or n_batches == 1
            if config.log_every_s > 0 and now - run.t_log >= config.log_every_s:
                due = True
            if run.dist.main and due:
                run.t_log = now
                logger.info(
                    "step %d epoch %d (%d/%d) loss %.6f (%.2f s/step)",
                    st.step, epoch, n_batches, len(loader), running / n_batches, (now - t_epoch) / n_batches,
                )  # fmt: skip
            if config.max_steps > 0 and st.step >= config.max_steps:
                break
    return running / max(n_batches, 1), t_epoch


def _validate_epoch(run: _Run, stage: TrainStageConfig, epoch: int) -> dict[str, float]:
    """The validation metrics of the epoch (with the camera Score every ``val_score_every`` epochs); ``{}``
    without validation data (and on the other processes)."""
    if run.val_loader is None:
        return {}
    every = run.config.val_score_every
    with_score = every > 0 and (epoch + 1) % every == 0
    annotations = run.val_annotations if with_score else None
    return validate(run.model, run.runner, run.val_loader, stage.loss, annotations, stage.target)


def _end_epoch(
    run: _Run,
    stage: TrainStageConfig,
    scheduler: Any,
    metrics: Mapping[str, float],
    train_loss: float,
    t_stage: float,
) -> tuple[bool, bool]:
    """Count the epoch: the plateau scheduler and the early-stop counter follow the monitored loss (rank 0's
    validation loss, else its training loss, and its clock: every process follows).

    Returns:
        (stop the stage, stop the run).
    """
    st, config = run.state, run.config
    monitor, elapsed_stage, elapsed_run = broadcast(
        [metrics.get("loss", train_loss), time.monotonic() - t_stage, time.monotonic() - run.t_run], run.dist
    )
    scheduler.step(monitor)
    if monitor < st.best_stage_loss - 1e-12:
        st.best_stage_loss, st.stale = monitor, 0
    else:
        st.stale += 1
    st.epoch += 1
    st.stage_epoch += 1
    st.elapsed = elapsed_run
    st.stage_elapsed = elapsed_stage
    stop_stage = st.stale >= stage.early_stop or (stage.max_minutes > 0 and elapsed_stage >= 60 * stage.max_minutes)
    stop_run = (config.time_limit_minutes > 0 and st.elapsed >= 60 * config.time_limit_minutes) or run.capped()
    return stop_stage, stop_run


def _checkpoint(
    run: _Run,
    stage: TrainStageConfig,
    optimizer: Any,
    scheduler: Any,
    epoch: int,
    metrics: Mapping[str, float],
    train_loss: float,
    t_epoch: float,
) -> None:
    """Rank 0 after an epoch: a ``history.jsonl`` line, ``last.safetensors``, ``best.safetensors`` when the
    selection value improved, and ``state.pt`` (optimizer, scheduler, counters) for ``--resume``."""
    st, config = run.state, run.config
    record = {
        "epoch": epoch,
        "stage": st.stage,
        "loss_name": stage.loss,
        "target": stage.target or run.runner.codec.config.target,
        "step": st.step,
        "train_loss": train_loss,
        "lr": optimizer.param_groups[0]["lr"],
        "epoch_s": time.monotonic() - t_epoch,
        "elapsed_s": st.elapsed,
        **{f"val_{k}": v for k, v in metrics.items()},
    }
    logger.info(
        "epoch %d: %s", epoch, json.dumps({k: round(v, 5) if isinstance(v, float) else v for k, v in record.items()})
    )
    with (run.out / "history.jsonl").open("a") as f:
        f.write(json.dumps(record) + "\n")
    meta = {
        "model": config.model.to_dict(),
        "codec": config.resolved_codec.to_dict(),
        "input_wh": list(config.data.input_wh),
        "config": run.resolved,
        "epoch": epoch,
        "step": st.step,
        "val": metrics,
    }
    save_weights(run.out / "last.safetensors", run.model, meta)
    value = selection_value(metrics, config.select) if metrics else train_loss
    if value < st.best:
        st.best = value
        save_weights(run.out / "best.safetensors", run.model, meta)
        run.summary["best"] = {"epoch": epoch, "step": st.step, **metrics}
    atomic_write(run.out / "state.pt", state_bytes(optimizer, scheduler, st))


def _finish(run: _Run) -> dict[str, Any]:
    """Write ``summary.json`` (rank 0) and wait for every process; the summary."""
    st, dist = run.state, run.dist
    if dist.main:
        run.summary.update(
            {
                "epochs": st.epoch,
                "steps": st.step,
                "elapsed_s": st.elapsed,
                "frames_seen": st.step * run.config.data.batch_size * dist.world,
            }
        )
        # state.pt keeps the last epoch's counters (not the finished-stage index), so --resume with larger
        # max_epochs / max_minutes / time_limit_minutes continues the last stage
        atomic_write(run.out / "summary.json", json.dumps(run.summary, indent=2).encode())
    if dist.world > 1:
        import torch.distributed as tdist

        tdist.barrier()
    return run.summary
