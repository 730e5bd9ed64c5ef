"""The ``pitchcal`` command line: a thin typer app; each command module parses options and calls the library.

Command modules import their heavy dependencies (torch, the renderer) inside the command functions, so that
``pitchcal --help`` and the fast commands start quickly.
"""

from __future__ import annotations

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
    app()


__all__ = ["app", "main"]
