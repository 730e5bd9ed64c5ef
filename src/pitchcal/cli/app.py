"""The shared typer application object."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, NoReturn

import typer

try:  # boolean flags take no value: show no ``<bool>`` placeholder in the rich help (every command)
    from typer.core import TyperOption as _TyperOption

    _display_type_rich = _TyperOption.display_type_rich

    def _flag_display_type(self: _TyperOption, ctx: object) -> str | None:
        if getattr(self, "is_flag", False) and self.metavar is None:
            return None
        return _display_type_rich(self, ctx)  # type: ignore[arg-type]

    _TyperOption.display_type_rich = _flag_display_type  # type: ignore[method-assign,assignment]
except (ImportError, AttributeError):  # another typer: its own rendering
    pass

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


def fail(message: str, code: int = 2) -> NoReturn:
    """End the command with one line on stderr (``error: ...``) and a non-zero exit code."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def parse_wh(text: str | None) -> tuple[int, int] | None:
    """A ``WxH`` option such as ``960x540`` -> (W, H); None when not given."""
    if not text:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"expected WxH such as 960x540, got {text!r}") from None
    if w < 2 or h < 2:
        raise typer.BadParameter(f"image size must be at least 2x2, got {text!r}")
    return w, h


def write_png(path: Path, image: Any) -> None:
    """:func:`pitchcal.pipeline.images.write_png` (OpenCV is imported when a command runs, not at start-up)."""
    from pitchcal.pipeline.images import write_png as write

    write(path, image)
