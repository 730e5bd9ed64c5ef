"""The SoccerNet metric over many frames: in this process for small runs, else in a pool of forked workers that
each hold the ground-truth and prediction sources once (what ``pitchcal evaluate`` runs)."""

from __future__ import annotations

from typing import Any

from pitchcal.evaluate.discovery import Source
from pitchcal.evaluate.records import FrameRecord
from pitchcal.run import rate_progress

__all__ = ["default_workers", "run_evaluation"]

_IN_PROCESS_BELOW = 96
"""Runs with fewer frames than this stay in one process: a worker pool costs more than it saves."""

# worker state, set once per process by _init_worker (inherited over fork)
_STATE: dict[str, Any] = {}


def _init_worker(
    gt: Source, pred: Source | None, image_wh: tuple[int, int], thresholds: tuple[float, ...]
) -> None:
    _STATE.update(gt=gt, pred=pred, image_wh=image_wh, thresholds=thresholds)


def _work(tasks: list[tuple[str, str | None]]) -> list[FrameRecord]:
    from pitchcal.evaluate import evaluate_sources_batch

    return evaluate_sources_batch(
        _STATE["gt"], tasks, _STATE["pred"], _STATE["image_wh"], _STATE["thresholds"]
    )


def default_workers() -> int:
    """All the cores this process may run on (:func:`pitchcal.run.usable_cpus`)."""
    from pitchcal.run import usable_cpus

    return usable_cpus()


def run_evaluation(
    gt: Source,
    ids: list[str],
    pred: Source | None,
    preds: dict[str, str],
    image_wh: tuple[int, int],
    thresholds: tuple[float, ...],
    workers: int,
    progress: bool = True,
) -> list[FrameRecord]:
    """Score every GT frame (in GT order), in this process or a pool of forked workers."""
    import multiprocessing as mp

    from pitchcal.evaluate import BATCH_FRAMES

    tasks = [(i, preds.get(i)) for i in ids]
    batches = [tasks[k : k + BATCH_FRAMES] for k in range(0, len(tasks), BATCH_FRAMES)]
    records: list[FrameRecord] = []
    with rate_progress("evaluating", "frames", quiet=not progress, total=len(tasks), transient=True) as bar:
        if workers <= 1 or len(tasks) < _IN_PROCESS_BELOW:
            _init_worker(gt, pred, image_wh, thresholds)
            for batch in batches:
                records.extend(_work(batch))
                bar.advance(len(batch))
            return records
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else None)  # fork: no re-import in the workers
        chunk = max(1, min(4, len(batches) // (workers * 4)))
        with ctx.Pool(workers, initializer=_init_worker, initargs=(gt, pred, image_wh, thresholds)) as pool:
            for recs in pool.imap(_work, batches, chunksize=chunk):
                records.extend(recs)
                bar.advance(len(recs))
    return records
