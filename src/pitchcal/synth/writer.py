"""Write synthetic frames as a SoccerNet-style split folder, resumably and the same for any number of workers.

Layout of ``DIR``::

    DIR/<id>.jpg                  the frame (ids 00000, 00001, ...)
    DIR/<id>.json                 its SoccerNet annotation (the only .json files at the top level)
    DIR/cameras/camera_<id>.json  the ground-truth camera (SoccerNet camera JSON)
    DIR/truth/<id>.json           exact keypoints and lines: {"id", "keypoints": 57 x [x, y] | null,
                                  "lines": 23 x [[x1, y1], [x2, y2]] | null, "view"}

Every file is written atomically (temp file + rename) and the annotation last, so a frame whose four files
exist is complete; a rerun skips complete frames. Frame ``i`` depends only on ``(seed, i)``, so the bytes are
the same whatever the number of workers or the order of completion.

``DIR/.synth-run`` (JSON; no ``.json`` ending, so the top level keeps only annotations) holds the run key
(:mod:`pitchcal.pipeline.runs`: the digest of the seed, the whole :class:`~pitchcal.synth.frames.SynthConfig` and
the version) and that document. A rerun resumes only a folder of the same key; frames of another seed or settings (or of a pitchcal before the key) are written again, and frames of
that other set beyond this run's ``n`` are removed, so a folder never mixes two sets.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pitchcal._io import atomic_write, is_disk_error
from pitchcal.pipeline.runs import RunKey, digest
from pitchcal.run import mp_context
from pitchcal.synth.frames import SynthConfig, SynthFrame, render_frame

logger = logging.getLogger(__name__)

__all__ = [
    "RUN_FILE",
    "FrameOutcome",
    "contact_sheet",
    "frame_id",
    "frame_paths",
    "split_run_key",
    "truth_record",
    "write_frame",
    "write_split",
]

JPEG_QUALITY = 95
ID_DIGITS = 5
RUN_FILE = ".synth-run"
"""The split's run key file (see the module docstring)."""


def frame_id(index: int) -> str:
    """Zero-padded id of frame ``index`` (``00000``; more digits past 99999)."""
    return f"{index:0{ID_DIGITS}d}"


def frame_paths(out: Path, index: int) -> dict[str, Path]:
    """The four files of frame ``index`` under ``out`` (keys: image, annotation, camera, truth)."""
    fid = frame_id(index)
    return {
        "image": out / f"{fid}.jpg",
        "camera": out / "cameras" / f"camera_{fid}.json",
        "truth": out / "truth" / f"{fid}.json",
        "annotation": out / f"{fid}.json",
    }


def _points_or_none(a: np.ndarray) -> list:
    return [None if not np.all(np.isfinite(p)) else np.asarray(p, dtype=float).tolist() for p in a]


def truth_record(frame: SynthFrame, fid: str) -> dict:
    """The exact keypoints and lines of a frame as the keypoints JSONL record (pixels, null = not visible)."""
    return {
        "id": fid,
        "keypoints": _points_or_none(frame.keypoints),
        "lines": _points_or_none(frame.lines),
        "view": frame.view,
    }


def write_frame(out: Path, frame: SynthFrame, index: int) -> None:
    """Write one frame's four files atomically, the annotation last."""
    paths = frame_paths(out, index)
    ok, buf = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for frame {index}")
    atomic_write(paths["image"], buf.tobytes())
    frame.camera.to_json(paths["camera"])
    atomic_write(paths["truth"], json.dumps(truth_record(frame, frame_id(index))))
    atomic_write(paths["annotation"], json.dumps(frame.annotation))


def is_complete(out: Path, index: int) -> bool:
    return all(p.exists() for p in frame_paths(out, index).values())


def split_run_key(seed: int, config: SynthConfig) -> dict[str, object]:
    """What a split's frames depend on: the seed, every setting of ``config`` and the version, with their digest
    (``run_key``). Written to ``DIR/.synth-run``; a resumed split reuses only frames of the same ``run_key``."""
    from pitchcal import __version__

    doc: dict[str, object] = {"seed": int(seed), "config": dataclasses.asdict(config), "version": __version__}
    return {"run_key": digest(doc), **doc}


def _frame_indices(out: Path) -> list[int]:
    """Indices of the frames with any of their files in ``out`` (ids of ``frame_id`` form only)."""
    pattern = re.compile(rf"(?:camera_)?(\d{{{ID_DIGITS},}})\.(?:jpg|json)")
    found: set[int] = set()
    for folder in (out, out / "cameras", out / "truth"):
        if folder.is_dir():
            found.update(int(m.group(1)) for p in folder.iterdir() if (m := pattern.fullmatch(p.name)))
    return sorted(found)


def _stale_frames(out: Path, key: RunKey) -> list[int]:
    """The frames in ``out`` that another run key made (all of them when the folder has none or another one)."""
    try:
        earlier = json.loads((out / RUN_FILE).read_text()).get("run_key")
    except (OSError, ValueError, AttributeError):
        earlier = None
    return [] if key.owns(earlier) else _frame_indices(out)


def _remove_frame(out: Path, index: int) -> None:
    for p in frame_paths(out, index).values():
        p.unlink(missing_ok=True)


@dataclass(frozen=True)
class FrameOutcome:
    """Outcome of one frame: ``error`` is None on success, else the exception type and message."""

    index: int
    skipped: bool = False
    error: str | None = None
    replaced: bool = False  # a frame of another seed or settings was there and is written again


def _job(args: tuple[str, int, int, SynthConfig]) -> FrameOutcome:
    out, seed, index, config = args
    try:
        write_frame(Path(out), render_frame(seed, index, config), index)
    except Exception as e:  # a per-frame failure is reported, never fatal for the batch
        if is_disk_error(e):  # but a full or read-only disk is the batch's end
            raise
        logger.exception("frame %d failed", index)
        return FrameOutcome(index, error=f"{type(e).__name__}: {e}")
    return FrameOutcome(index)


def _init_worker() -> None:
    cv2.setNumThreads(1)


def write_split(
    out: Path,
    n: int,
    seed: int = 0,
    config: SynthConfig = SynthConfig(),  # noqa: B008
    workers: int = 1,
    on_result: Callable[[FrameOutcome], None] | None = None,
) -> list[FrameOutcome]:
    """Write frames ``0 .. n-1`` of set ``seed`` to ``out``, skipping complete ones of the same run key
    (:func:`split_run_key`; frames of another are written again, those beyond ``n`` removed).

    Args:
        out: the split folder. n: number of frames. workers: processes (1 = in this process; more start a forkserver pool, so a script calling
            this must do so under ``if __name__ == "__main__":``).
        on_result: called once per frame as it completes (e.g. to advance a progress bar).

    Returns:
        one :class:`FrameOutcome` per frame, in index order.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = split_run_key(seed, config)
    stale = set(_stale_frames(out, RunKey(str(key["run_key"]))))
    for i in stale:  # another set's frames: none is kept, so the folder never mixes two sets
        _remove_frame(out, i)
    if stale:
        logger.warning("%d frames in %s came from another seed or settings: removed, this run writes its own", len(stale), out)
    atomic_write(out / RUN_FILE, json.dumps(key, indent=1, default=list) + "\n")
    results: dict[int, FrameOutcome] = {}
    todo = []
    for i in range(n):
        if is_complete(out, i):
            results[i] = FrameOutcome(i, skipped=True)
            if on_result is not None:
                on_result(results[i])
        else:
            todo.append(i)
    jobs = [(str(out), seed, i, config) for i in todo]
    replaced = {i for i in todo if i in stale}
    done: Iterable[FrameOutcome]
    if workers <= 1 or len(jobs) <= 1:
        done = map(_job, jobs)
        for r in done:
            results[r.index] = r = dataclasses.replace(r, replaced=r.index in replaced)
            if on_result is not None:
                on_result(r)
    else:
        chunk = max(1, min(8, math.ceil(len(jobs) / (4 * workers))))
        # the run layer's start method (forkserver: a forked child of a process whose OpenCV or torch thread pool
        # has run can deadlock in its first cv2 call, seen with pytest-xdist workers)
        with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, mp_context=mp_context()) as pool:
            for r in pool.map(_job, jobs, chunksize=chunk):
                results[r.index] = r = dataclasses.replace(r, replaced=r.index in replaced)
                if on_result is not None:
                    on_result(r)
    return [results[i] for i in range(n)]


_PALETTE = [
    (255, 80, 80), (80, 255, 80), (80, 80, 255), (255, 255, 0), (255, 0, 255), (0, 255, 255), (255, 160, 0),
    (160, 0, 255), (0, 160, 255), (255, 0, 160), (160, 255, 0), (0, 255, 160), (200, 200, 200),
]  # fmt: skip


def draw_annotation(image: np.ndarray, annotation: dict, scale: float = 1.0) -> np.ndarray:
    """Draw a SoccerNet annotation (points per class, straight classes joined) on a copy of ``image``."""
    from pitchcal.pitch import Marking

    out = image.copy()
    h, w = image.shape[:2]
    sx, sy = (w / scale - 1) * scale, (h / scale - 1) * scale
    for k, (name, pts) in enumerate(sorted(annotation.items())):
        colour = _PALETTE[k % len(_PALETTE)]
        xy = np.array([[p["x"] * sx, p["y"] * sy] for p in pts], dtype=np.float64)
        if len(xy) == 0:
            continue
        try:
            conic = Marking.from_name(name).is_conic
        except KeyError:
            conic = False
        if not conic and len(xy) >= 2:
            cv2.polylines(out, [np.round(xy * 16).astype(np.int32)], False, colour, 1, cv2.LINE_AA, 4)
        for x, y in xy:
            cv2.circle(out, (int(round(x * 16)), int(round(y * 16))), 3 * 16, colour, 1, cv2.LINE_AA, 4)
    return out


def contact_sheet(
    seed: int = 0,
    config: SynthConfig = SynthConfig(),
    n: int = 16,
    cols: int = 4,  # noqa: B008
    tile_wh: tuple[int, int] = (480, 270),
    start: int = 0,
) -> np.ndarray:
    """A (rows*th, cols*tw, 3) uint8 sheet of frames ``start..start+n-1`` with their annotations drawn."""
    tw, th = tile_wh
    rows = math.ceil(n / cols)
    sheet = np.zeros((rows * th, cols * tw, 3), np.uint8)
    for k in range(n):
        frame = render_frame(seed, start + k, config)
        small = cv2.resize(frame.image, (tw, th), interpolation=cv2.INTER_AREA)
        scale = tw / frame.image.shape[1]
        tile = draw_annotation(small, frame.annotation, scale)
        cv2.putText(
            tile,
            f"{frame_id(start + k)} {frame.view}",
            (6, th - 8),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        r, c = divmod(k, cols)
        sheet[r * th : (r + 1) * th, c * tw : (c + 1) * tw] = tile
    return sheet
