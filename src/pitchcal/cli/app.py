"""The shared typer application object."""

from __future__ import annotations

import logging

import typer

app = typer.Typer(
    name="pitchcal",
    help="Calibrate soccer broadcast cameras: SoccerNet metric, annotation keypoints, calibration, synthetic data.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="Log debug messages.")) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
