"""``pitchcal synth``: synthetic broadcast frames with exact ground truth (a SoccerNet-style split folder)."""

from __future__ import annotations

from pathlib import Path

import typer

from pitchcal.cli.app import app, hold_output
from pitchcal.run import rate_progress


@app.command("synth")
def synth(
    n: int = typer.Option(100, "--n", min=0, help="Number of frames (ids 00000 .. n-1)."),
    out: Path | None = typer.Option(
        None, "--out", help="Split folder to write (<id>.jpg, <id>.json, cameras/, truth/)."
    ),
    seed: int = typer.Option(0, "--seed", min=0, help="Data set seed; frame i depends only on (seed, i)."),
    width: int = typer.Option(960, "--width", min=8, help="Image width in pixels."),
    height: int = typer.Option(540, "--height", min=8, help="Image height in pixels."),
    workers: int = typer.Option(
        1, "--workers", min=1, help="Worker processes (the output bytes do not depend on it)."
    ),
    other_views: float = typer.Option(
        0.15, "--other-views", min=0.0, max=1.0, help="Share of behind-goal, tactical and close-up cameras."
    ),
    high_wide: float = typer.Option(
        0.12, "--high-wide", min=0.0, max=1.0,
        help="Share of high, wide scouting-feed cameras (0 with --other-views 0: broadcast cameras only).",
    ),
    distortion: float = typer.Option(
        0.2, "--distortion", min=0.0, max=1.0, help="Share of cameras with mild radial distortion."
    ),
    players: bool = typer.Option(
        True, "--players/--no-players", help="Draw players and referees (occluders)."
    ),
    preview: Path | None = typer.Option(
        None,
        "--preview",
        help="Write a 4x4 contact sheet (PNG) of frames 0-15 with their annotations instead of a folder.",
    ),
    sequence: bool = typer.Option(
        False,
        "--sequence",
        help="Write a broadcast-like video instead of single frames: tripod shots with smooth pan/tilt/zoom "
        "separated by cuts, players moving; --out gets sequence.mp4, cameras/camera_<frame>.json, annotations "
        "and sequence.json (cuts, shots). --n is ignored; --seed picks the sequence.",
    ),
    shots: int = typer.Option(4, "--shots", min=1, help="With --sequence: number of shots (cuts = shots - 1)."),
) -> None:
    """Render synthetic broadcast frames: realistic cameras, annotations as annotators click them, exact truth.

    Resumable: complete frames in --out of the same --seed and settings are kept (another set's frames are
    written again). Each frame's files are written atomically."""
    if out is not None:
        hold_output(out)
    from dataclasses import replace

    import cv2

    from pitchcal._io import atomic_path
    from pitchcal.synth.frames import SynthConfig
    from pitchcal.synth.writer import FrameOutcome, contact_sheet, write_split

    base = SynthConfig()
    config = replace(
        base,
        image_wh=(width, height),
        cameras=replace(
            base.cameras, other_views_share=other_views, high_wide_share=high_wide, distortion_prob=distortion
        ),
        scene=replace(base.scene, players=players),
    )
    if preview is None and out is None:
        raise typer.BadParameter("give --out DIR (a split folder) or --preview PNG")
    if sequence:
        if out is None:
            raise typer.BadParameter("--sequence needs --out DIR")
        _write_sequence(out, seed, (width, height), shots, other_views, distortion)
        return
    if preview is not None:
        sheet = contact_sheet(seed, config)
        with atomic_path(preview, suffix=".tmp" + preview.suffix) as tmp:  # imwrite picks the format by name
            if not cv2.imwrite(str(tmp), sheet):
                raise typer.BadParameter(f"cannot write {preview}")
        typer.echo(f"contact sheet of 16 frames (seed {seed}) -> {preview}")
        if out is None:
            return
    assert out is not None
    failures: list[FrameOutcome] = []
    skipped = replaced = 0
    with rate_progress("synth", "frames", total=n) as bar:

        def on_result(r: FrameOutcome) -> None:
            nonlocal skipped, replaced
            skipped += r.skipped
            replaced += r.replaced
            if r.error is not None:
                failures.append(r)
            bar.advance()

        write_split(out, n, seed, config, workers=workers, on_result=on_result)
    for r in failures:
        typer.echo(f"frame {r.index:05d} failed: {r.error}", err=True)
    again = f", {replaced} of another seed or settings written again" if replaced else ""
    typer.echo(
        f"{n - len(failures)} of {n} frames in {out} ({skipped} already there{again}, {len(failures)} failed)"
    )
    if failures:
        raise typer.Exit(1)


def _write_sequence(
    out: Path, seed: int, image_wh: tuple[int, int], shots: int, other_views: float, distortion: float
) -> None:

    from pitchcal.synth.sequence import SequenceConfig, write_sequence

    config = SequenceConfig(
        image_wh=image_wh, shots=shots, other_views=other_views, distortion_prob=distortion
    )
    with rate_progress("synth --sequence", "frames") as bar:
        info = write_sequence(out, seed, config, progress=bar)
    typer.echo(
        f"sequence {seed}: {info['frames']} frames, {len(info['cuts'])} cuts (at {info['cuts']}) -> {out}"  # type: ignore[arg-type]
    )
