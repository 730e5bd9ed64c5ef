"""The ``pitchcal`` command line: a thin typer app; each command module parses options and calls the library.

Command modules import their heavy dependencies (torch, the renderer) inside the command functions, so that
``pitchcal --help`` and the fast commands start quickly.
"""

from __future__ import annotations

import gc

# Each module registers its commands on ``app`` when imported.
from pitchcal.cli import (
    annotations_cmd,  # noqa: E402,F401  (keypoints, show-annotations)
    calibrate_cmd,  # noqa: E402,F401  (calibrate-annotations, calibrate-keypoints, tune)
    evaluate_cmd,  # noqa: E402,F401  (issue: foundation / evaluator)
    homography_cmd,  # noqa: E402,F401  (evaluate-homography)
    inference_cmd,  # noqa: E402,F401  (calibrate, submit)
    line_head_cmd,  # noqa: E402,F401  (train-line-head)
    points_cmd,  # noqa: E402,F401  (import-keypoints, evaluate-points)
    project_cmd,  # noqa: E402,F401  (project, minimap, tracks)
    synth_cmd,  # noqa: E402,F401  (synth)
    train_cmd,  # noqa: E402,F401  (train)
    video_cmd,  # noqa: E402,F401  (video)
)
from pitchcal.cli.app import app


def main() -> None:
    """The ``pitchcal`` script. The process ends with the command, so its objects are frozen first
    (:func:`gc.freeze`): the interpreter's final garbage collections then have nothing to traverse. They took
    0.15-0.2 s of a one-image ``pitchcal calibrate`` (1.0-1.6 s in all) on this project's machine, and freed
    nothing that the end of the process does not; reference counting still closes files and runs the exit
    handlers as before."""
    try:
        app()
    finally:
        gc.freeze()


__all__ = ["app", "main"]
