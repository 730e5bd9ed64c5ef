"""The ``pitchcal`` command line: a thin typer app; each command module parses options and calls the library.

Command modules import their heavy dependencies (torch, the renderer) inside the command functions, so that
``pitchcal --help`` and the fast commands start quickly.
"""

from __future__ import annotations

import gc
import os
import sys

_TORCH_COMMANDS = ("train", "train-line-head", "export-weights", "export-onnx")
"""The commands that run torch, whose matrix products may go through OpenBLAS on some platforms."""


def _one_blas_thread() -> None:
    """At the start of a ``pitchcal`` process (numpy not loaded yet), one OpenBLAS thread unless the user set
    ``OPENBLAS_NUM_THREADS``: the commands' matrices are small (3x3 to 9x9) and their runs keep the CPUs busy with
    model passes, so the BLAS threads only spin. Each of the process's OpenBLAS copies (numpy's, SciPy's,
    OpenCV's) starts its worker threads when it loads, and they spin ~0.1 s before they sleep: 0.3-0.4 of the
    1.5-2.1 CPU s of a one-image ``pitchcal calibrate`` on this project's 2-CPU machine (four interleaved pairs).
    Left alone: a process that loaded numpy before (a program or a test calling :data:`app`) and the torch
    commands."""
    command = next((a for a in sys.argv[1:] if not a.startswith("-")), None)  # after the global options (-v)
    if "numpy" in sys.modules or command in _TORCH_COMMANDS:
        return
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


_one_blas_thread()

# Each module registers its commands on ``app`` when imported (after the BLAS setting: they load numpy).
from pitchcal.cli import (  # noqa: E402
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
from pitchcal.cli.app import app  # noqa: E402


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
