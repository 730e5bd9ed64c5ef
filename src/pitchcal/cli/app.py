"""The shared typer application object."""

from __future__ import annotations

import atexit
import contextlib
import errno
import logging
import signal
import threading
from pathlib import Path
from typing import Any, NoReturn

import typer
from typer.core import TyperGroup

EXIT_IO = 74
"""Exit code when the file system refuses a write or read (full disk, read-only folder, no permission)."""
EXIT_BUSY = 75
"""Exit code when another run holds the output folder (try again later: sysexits' EX_TEMPFAIL)."""

_OS_REASONS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
}


def os_error_line(e: OSError) -> str:
    """An OSError -> one line naming the file and the reason (``no space left on the device: out/x.json``)."""
    reason = _OS_REASONS.get(e.errno or -1) or e.strerror or str(e)
    where = e.filename if e.filename is not None else None
    return f"{reason}: {where}" if where else f"{reason} ({type(e).__name__})"


_command_resources: list[contextlib.ExitStack] = []
"""What the running command holds until it ends (its output locks), innermost last."""


class _Group(TyperGroup):
    """The root command: an OSError that escapes a command (a full disk, a read-only or forbidden folder) ends it
    with one ``error:`` line and :data:`EXIT_IO`, never a traceback."""

    def invoke(self, ctx: Any) -> Any:
        try:
            with contextlib.ExitStack() as resources:
                _command_resources.append(resources)
                try:
                    return super().invoke(ctx)
                finally:
                    _command_resources.remove(resources)
        except OSError as e:
            if isinstance(e, BrokenPipeError):  # `pitchcal ... | head`: the reader left
                raise typer.Exit(1) from None
            typer.echo(f"error: {os_error_line(e)}", err=True)
            raise typer.Exit(EXIT_IO) from None


app = typer.Typer(
    cls=_Group,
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
    from pitchcal.run import bound_heap

    bound_heap()  # before the first frame or image: the resident memory of a long run stays bounded


def fail(message: str, code: int = 2) -> NoReturn:
    """End the command with one line on stderr (``error: ...``) and a non-zero exit code."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def hold_output(folder: Path) -> None:
    """Make this command the only writer of ``folder`` until it ends (:class:`pitchcal._lock.OutputLock`, released
    when the command returns, fails or is stopped by SIGINT/SIGTERM; a kill -9 leaves a stale lock the next run
    takes over). Another live run holding it: one ``error:`` line and exit :data:`EXIT_BUSY`, nothing written."""
    from pitchcal._lock import OutputBusy, OutputLock

    lock = OutputLock(folder)
    try:
        lock.acquire()
    except OutputBusy as e:
        fail(str(e), EXIT_BUSY)
    if _command_resources:
        _command_resources[-1].callback(lock.release)
    else:  # called outside a command (a script): held until the interpreter exits
        atexit.register(lock.release)
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _exit_on_sigterm)  # unwind: the lock and temporary files are cleaned up


def _exit_on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)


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
