"""``pitchcal keypoints`` (annotations -> keypoints JSONL) and ``pitchcal show-annotations`` (a drawing to check)."""

from __future__ import annotations

import json
import logging
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import typer

from pitchcal.cli.app import app, write_png
from pitchcal.run import map_with_progress

log = logging.getLogger(__name__)


def _derive_file(args: tuple[str, int, int, float]) -> dict[str, Any]:
    """Worker: one annotation file -> its JSONL record (never raises)."""
    from pitchcal.annotations import AnnotationError, derive, load_annotation

    path, width, height, margin = args
    pid = Path(path).stem
    try:
        ann = load_annotation(path)
    except AnnotationError as exc:
        return {"id": pid, "error": str(exc)}
    try:
        d = derive(ann, width, height, margin)
    except Exception as exc:  # noqa: BLE001 - a bug must not stop the batch; reported per file
        log.exception("unexpected failure on %s", path)
        return {"id": pid, "error": f"unexpected {type(exc).__name__}: {exc}"}
    rec = d.to_record(pid)
    rec["_reflection"] = d.reflection
    return rec


@app.command("keypoints")
def keypoints_cmd(
    annotations: Path = typer.Option(
        ..., "--annotations", help="Folder of SoccerNet annotation files <id>.json."
    ),
    out: Path = typer.Option(..., "--out", help="Output JSONL file (one line per image, sorted by id)."),
    width: int = typer.Option(960, "--width", help="Image width in pixels."),
    height: int = typer.Option(540, "--height", help="Image height in pixels."),
    margin: float = typer.Option(
        3.0, "--margin", help="Keypoints farther than this outside the image are null."
    ),
    workers: int = typer.Option(0, "--workers", help="Worker processes (0 = all cores)."),
) -> None:
    """Derive the 57 keypoints and 23 line targets from every annotation in a folder."""

    from rich.console import Console
    from rich.table import Table

    from pitchcal._io import atomic_write
    from pitchcal.pitch import CONIC_MARKINGS, LINE_CONIC_SOURCES, LINE_LINE_SOURCES, TANGENT_SOURCES

    console = Console(stderr=True)
    if not annotations.is_dir():
        console.print(f"[red]not a folder: {annotations}")
        raise typer.Exit(2)
    files = sorted(p for p in annotations.glob("*.json") if not p.name.startswith("camera_"))
    if not files:
        console.print(f"[red]no <id>.json files in {annotations}")
        raise typer.Exit(2)
    del CONIC_MARKINGS
    n_workers = workers if workers > 0 else (os.cpu_count() or 1)
    jobs = [(str(f), width, height, margin) for f in files]
    records: list[dict[str, Any]] = map_with_progress(_derive_file, jobs, n_workers, "deriving keypoints")
    records.sort(key=lambda r: str(r["id"]))
    reflections = Counter(r.pop("_reflection", None) for r in records)
    atomic_write(out, "".join(json.dumps(r) + "\n" for r in records))

    ok = [r for r in records if "error" not in r]
    groups = {
        "line-line": [int(k) for k in LINE_LINE_SOURCES],
        "line-conic": [int(k) for k in LINE_CONIC_SOURCES],
        "tangent": [int(k) for k in TANGENT_SOURCES],
    }
    counts = np.array([sum(p is not None for p in r["keypoints"]) for r in ok]) if ok else np.zeros(0)
    table = Table(title=f"keypoints from {len(records)} annotations -> {out}")
    table.add_column("measure")
    table.add_column("value", justify="right")
    table.add_row("images", str(len(records)))
    table.add_row("errors (not JSON / unreadable)", str(len(records) - len(ok)))
    if len(counts):
        table.add_row("keypoints per image (mean / median)", f"{counts.mean():.2f} / {np.median(counts):.0f}")
        table.add_row("images with >= 6 keypoints", str(int(np.sum(counts >= 6))))
    for name, idx in groups.items():
        n = sum(1 for r in ok for i in idx if r["keypoints"][i] is not None and r["sources"][i] == name)
        table.add_row(f"{name} points per image", f"{n / max(len(ok), 1):.2f}")
    n_h = sum(1 for r in ok for s in r["sources"] if s == "homography")
    table.add_row("homography-filled points per image", f"{n_h / max(len(ok), 1):.2f}")
    ground = [i for i in range(57) if i not in (0, 1, 24, 25)]
    few = sum(1 for r in ok if sum(r["keypoints"][i] is not None for i in ground) < 4)
    table.add_row("images with < 4 ground points", str(few))
    table.add_row("left/right remaps", str(sum(bool(r["remapped"]) for r in ok)))
    table.add_row("reflected label sets repaired", str(reflections.get("repaired", 0)))
    table.add_row("inconsistent label sets (rejected)", str(reflections.get("inconsistent", 0)))
    dropped = sum(
        1 for r in ok if any("inconsistent with the rest of the annotation" in w for w in r["warnings"])
    )
    table.add_row("images with an inconsistent class dropped", str(dropped))
    console.print(table)


# ------------------------------------------------------------------------------------------- drawing
def render_derived(derived: Any, image: np.ndarray | None = None) -> np.ndarray:
    """Draw polylines, fitted lines and conics and the derived keypoints (with indices) on a BGR image.

    Args:
        derived: a :class:`pitchcal.annotations.Derived`. image: (H, W, 3) uint8 BGR, or None for a blank canvas.

    Returns:
        (H, W, 3) uint8 BGR drawing.
    """
    import cv2

    from pitchcal.geometry.conics import ellipse_points
    from pitchcal.geometry.lines import fit_line

    w, h = derived.image_wh
    canvas = np.full((h, w, 3), 40, np.uint8) if image is None else image.copy()
    if canvas.shape[:2] != (h, w):
        canvas = cv2.resize(canvas, (w, h))

    def pt(p: np.ndarray) -> tuple[int, int]:
        return int(round(float(p[0]))), int(round(float(p[1])))

    big = 4 * max(w, h)
    for pts in derived.line_points.values():
        f = fit_line(pts)
        if f is not None:
            a = f.centroid - big * f.direction
            b = f.centroid + big * f.direction
            cv2.line(canvas, pt(a), pt(b), (90, 90, 90), 1, cv2.LINE_AA)
    for fit in derived.conics.values():
        e = ellipse_points(fit, 360)
        cv2.polylines(canvas, [np.round(e).astype(np.int32)], True, (200, 120, 200), 1, cv2.LINE_AA)
    for m, pts in {**derived.line_points, **derived.conic_points}.items():
        colour = (0, 200, 255) if m.is_conic else (255, 200, 0)
        if not m.is_conic and len(pts) >= 2:
            cv2.polylines(canvas, [np.round(pts).astype(np.int32)], False, colour, 1, cv2.LINE_AA)
        for p in pts:
            cv2.circle(canvas, pt(p), 2, colour, -1, cv2.LINE_AA)
    colours = {
        "line-line": (0, 255, 0),
        "line-conic": (0, 0, 255),
        "tangent": (255, 0, 255),
        "homography": (255, 255, 255),
    }
    for i, (p, s) in enumerate(zip(derived.keypoints, derived.sources, strict=True)):
        if s is None or not np.all(np.isfinite(p)):
            continue
        c = colours.get(s, (255, 255, 255))
        cv2.drawMarker(canvas, pt(p), c, cv2.MARKER_CROSS, 10, 1, cv2.LINE_AA)
        cv2.putText(
            canvas, str(i), (pt(p)[0] + 4, pt(p)[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, c, 1, cv2.LINE_AA
        )
    y = 16
    for name, c in colours.items():
        cv2.putText(canvas, name, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv2.LINE_AA)
        y += 16
    return canvas


@app.command("show-annotations")
def show_annotations_cmd(
    file: Path = typer.Argument(..., help="A SoccerNet annotation file <id>.json."),
    out: Path = typer.Option(..., "--out", help="Output PNG."),
    image: Path | None = typer.Option(None, "--image", help="Draw on this frame instead of a blank canvas."),
    width: int = typer.Option(960, "--width", help="Image width in pixels."),
    height: int = typer.Option(540, "--height", help="Image height in pixels."),
) -> None:
    """Draw an annotation's polylines, fitted lines and conics and derived keypoints, to check them by eye."""

    from pitchcal.annotations import AnnotationError, derive, load_annotation

    try:
        ann = load_annotation(file)
    except AnnotationError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    d = derive(ann, width, height)
    img = None
    if image is not None:
        from pitchcal.pipeline.images import read_image

        try:
            img = read_image(image)
        except ValueError as e:
            typer.echo(f"error: cannot read image {image}: {e}", err=True)
            raise typer.Exit(1) from None
    canvas = render_derived(d, img)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        write_png(out, canvas)
    except ValueError:
        typer.echo("error: PNG encoding failed", err=True)
        raise typer.Exit(1) from None
    typer.echo(f"{out}: {d.n_keypoints} keypoints; warnings: {d.warnings}")
