"""Video jobs: one video calibrated into its output folder, locally or as a Ray task (what ``pitchcal video``
runs for each input), with the cameras between calibrated frames interpolated.

A job returns a :data:`VideoOutcome` and never raises for a video that cannot be opened (its error is the third
element), so a batch of videos goes on past a bad one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pitchcal.pipeline.runs import RunKey

__all__ = ["VideoOutcome", "detector_for", "detector_state", "run_video", "video_task", "videos_on_ray"]

VideoOutcome = tuple[str, dict[str, Any] | None, str | None]
"""A video's input, its summary as a dict (None: not opened) and its error."""


def detector_for(calibrator: Any, workers: int | None = 1) -> tuple[Callable[[list[Any]], list[Any]], RunKey]:
    """The video detector of a Calibrator (:func:`pitchcal.players.video.calibrator_detector`) and its run key
    (:class:`pitchcal.pipeline.runs.RunKey`: a resumed run reuses only results of the same one)."""
    from pitchcal.pipeline.runs import run_key
    from pitchcal.players.video import calibrator_detector

    return calibrator_detector(calibrator, workers or 1), run_key(calibrator, None)


def run_video(
    input: Path, out: Path, detect: Any, key: RunKey | str, opts: dict[str, Any],
    progress: Callable[[int, int | None], None] | None, workers: int | None = 1,
) -> VideoOutcome:  # fmt: skip
    """One video -> (input, its summary as a dict or None, the error of a video that cannot be opened).

    ``opts``: every, batch, overlay, config (:class:`pitchcal.video.VideoConfig`), keyframes. ``workers``: the
    local run's calibration workers (batches in flight: :func:`pitchcal.run.pipeline_threads`); None, one batch
    at a time (a Ray task: its actor holds one CPU, and the actors are the parallelism)."""
    from pitchcal.players.video import complete_cameras_file
    from pitchcal.run import pipeline_threads
    from pitchcal.video import FollowConfig, VideoError, process_video

    threads = 1 if workers is None else pipeline_threads(workers, int(opts["batch"]))
    follow = FollowConfig(every=int(opts.get("keyframes", FollowConfig.every)))
    try:
        s = process_video(input, out, detect, opts["config"], every=opts["every"], batch=opts["batch"],
                          overlay=opts["overlay"], progress=progress, run_key=key, workers=threads,
                          keyframes=follow)  # fmt: skip
    except VideoError as e:
        return str(input), None, str(e)
    n = complete_cameras_file(out, input, int(opts["every"]))
    return str(input), {**s.to_dict(), "interpolated": n}, None


def detector_state(spec: dict[str, Any]) -> tuple[Any, RunKey]:
    """A Ray worker's state, built once per worker: the detector of the Calibrator ``spec`` describes
    (:func:`pitchcal.pipeline.runs.calibrator_spec`) and its run key."""
    from pitchcal.pipeline.runs import build_calibrator

    return detector_for(build_calibrator(spec), 1)


def video_task(state: tuple[Any, RunKey], task: tuple[str, str, dict[str, Any]]) -> VideoOutcome:
    """A Ray task: one video with the worker's detector, one batch at a time (the actor holds one CPU: measured
    on 2 cores, two workers 1.72x one, where two batches in flight per task gave 1.34x), no progress bar (the
    driver counts videos)."""
    input, out, opts = task
    return run_video(Path(input), Path(out), state[0], state[1], opts, None, workers=None)


def videos_on_ray(
    jobs: Sequence[tuple[Path, Path]], opts: dict[str, Any], setup: Callable[[], Any], workers: int | None,
    address: str | None,
) -> list[VideoOutcome]:  # fmt: skip
    """(input, output folder) jobs as Ray tasks, one video each, on workers built by ``setup`` (a progress bar
    counts videos).

    Raises:
        pitchcal.run.EngineError: Ray cannot start.
    """
    from pitchcal.run import rate_progress, ray_map

    tasks = [(str(i), str(o), opts) for i, o in jobs]
    done: list[VideoOutcome] = []
    with rate_progress("videos", "videos") as tick:
        tick(0, len(jobs))
        for r in ray_map(video_task, tasks, setup, workers=workers, address=address):
            done.append(r)
            tick(len(done), len(jobs))
    return done
