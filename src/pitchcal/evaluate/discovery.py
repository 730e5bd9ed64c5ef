"""Where the frames are: GT ``<id>.json`` and predicted ``camera_<id>.json`` in folders, zips or split
subfolders, or the per-frame cameras of a ``cameras.jsonl``."""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pitchcal._io import iter_jsonl


class DiscoveryError(ValueError):
    """The GT or prediction location cannot be used (absent, empty, or ambiguous split folders)."""


NOT_FRAMES = ("per_match_info.json", "summary.json", "sequence.json")
"""JSON files that are never frames: SoccerNet metadata (which the official local script wrongly counts as a
frame) and the summaries pitchcal writes next to its cameras and sequences."""


def _is_gt_name(name: str) -> bool:
    return name.endswith(".json") and not name.startswith(("camera_", ".")) and name not in NOT_FRAMES


def _is_pred_name(name: str) -> bool:
    return name.startswith("camera_") and name.endswith(".json")


@dataclass(frozen=True)
class Source:
    """JSON files at one level of a folder or a zip archive (``prefix`` is ``""`` or ``"<split>/"``)."""

    path: Path
    is_zip: bool
    prefix: str = ""
    texts: Mapping[str, bytes] | None = field(default=None, compare=False, repr=False)
    """In-memory camera JSONs by name (a ``cameras.jsonl`` of ``pitchcal video``), read instead of files."""

    def read(self, name: str) -> bytes:
        if self.texts is not None:
            return self.texts[name]
        if self.is_zip:
            return _zip_handle(self.path).read(self.prefix + name)
        with open(
            os.path.join(self.path, self.prefix, name), "rb"
        ) as f:  # no Path objects: this is per frame
            return f.read()

    def describe(self) -> str:
        if self.texts is not None:
            return str(self.path)
        return f"{self.path}{'::' if self.is_zip else '/'}{self.prefix}"


_ZIPS: dict[tuple[int, Path], zipfile.ZipFile] = {}


def _zip_handle(path: Path) -> zipfile.ZipFile:
    """One open archive per process (a handle inherited over fork would share its file offset)."""
    key = (os.getpid(), path)
    zf = _ZIPS.get(key)
    if zf is None:
        zf = _ZIPS[key] = zipfile.ZipFile(path)
    return zf


def _levels(path: Path) -> tuple[bool, dict[str, list[str]]]:
    """File names at the top level (key ``""``) and in each first-level subfolder (key ``"<name>/"``)."""
    if not path.exists():
        raise DiscoveryError(f"{path} does not exist")
    levels: dict[str, list[str]] = {}
    if path.is_file():
        if not zipfile.is_zipfile(path):
            raise DiscoveryError(f"{path} is neither a folder nor a zip archive")
        with zipfile.ZipFile(path) as zf:
            for entry in zf.namelist():
                if entry.endswith("/") or entry.startswith("__MACOSX/"):
                    continue  # directory entries (`zip -r`) are not frames
                parts = entry.split("/")
                if len(parts) == 1:
                    levels.setdefault("", []).append(parts[0])
                elif len(parts) == 2:
                    levels.setdefault(parts[0] + "/", []).append(parts[1])
        return True, levels
    with os.scandir(path) as it:
        for e in it:
            if e.is_file():
                levels.setdefault("", []).append(e.name)
            elif e.is_dir() and not e.name.startswith("."):
                with os.scandir(e.path) as sub:
                    names = [s.name for s in sub if s.is_file()]
                if names:
                    levels[e.name + "/"] = names
    return False, levels


def find_ground_truth(path: str | Path) -> tuple[Source, list[str]]:
    """The GT frames: ``<id>.json`` at the top level of a folder or zip, else in its one split subfolder.

    Returns:
        ``(source, ids)`` with ids sorted; file ``<id>.json`` of ``source``.

    Raises:
        DiscoveryError: nothing found, or several split subfolders hold annotations (subfolders are never mixed).
    """
    p = Path(path)
    is_zip, levels = _levels(p)
    top = sorted(n for n in levels.get("", []) if _is_gt_name(n))
    if top:
        return Source(p, is_zip, ""), [n[: -len(".json")] for n in top]
    subs = {k: sorted(n for n in v if _is_gt_name(n)) for k, v in levels.items() if k}
    subs = {k: v for k, v in subs.items() if v}
    if not subs:
        if any(_is_pred_name(n) for n in levels.get("", [])):
            raise DiscoveryError(
                f"{p} holds camera_<id>.json predictions, not <id>.json annotations: are --gt and --pred swapped?"
            )
        raise DiscoveryError(f"no <id>.json annotation files in {p} or in a split folder of it")
    if len(subs) > 1:
        raise DiscoveryError(
            f"several split folders of {p} hold annotations ({', '.join(k.rstrip('/') for k in sorted(subs))}): "
            "point --gt at one of them"
        )
    ((prefix, names),) = subs.items()
    return Source(p, is_zip, prefix), [n[: -len(".json")] for n in names]


def find_predictions(
    path: str | Path, split: str | None = None, gt_ids: Sequence[str] | None = None
) -> tuple[Source, dict[str, str]]:
    """The predicted cameras: ``camera_<id>.json``, flat or under one split folder, in a folder or a zip; or
    the per-frame cameras of a ``cameras.jsonl`` (``pitchcal video``).

    Args:
        path: folder, zip or ``.jsonl``. split: the GT's split folder name, preferred when several subfolders
            hold cameras. gt_ids: the GT ids, to match a JSONL's frame indices (id ``000012`` = frame 12).

    Returns:
        ``(source, {id: file name})``.

    Raises:
        DiscoveryError: the path does not exist or is ambiguous (several split folders, none named ``split``).
    """
    p = Path(path)
    if p.suffix.lower() == ".jsonl" and p.is_file():
        return cameras_jsonl_predictions(p, gt_ids)
    is_zip, levels = _levels(p)
    top = [n for n in levels.get("", []) if _is_pred_name(n)]
    if top:
        return Source(p, is_zip, ""), {n[len("camera_") : -len(".json")]: n for n in top}
    subs = {k: [n for n in v if _is_pred_name(n)] for k, v in levels.items() if k}
    subs = {k: v for k, v in subs.items() if v}
    if not subs:
        return Source(p, is_zip, ""), {}
    if len(subs) > 1:
        want = f"{split}/" if split else None
        if want not in subs:
            raise DiscoveryError(
                f"several split folders of {p} hold cameras ({', '.join(k.rstrip('/') for k in sorted(subs))}): "
                "point --pred at one of them"
            )
        subs = {want: subs[want]}
    ((prefix, names),) = subs.items()
    return Source(p, is_zip, prefix), {n[len("camera_") : -len(".json")]: n for n in names}


def cameras_jsonl_predictions(
    path: Path, gt_ids: Sequence[str] | None = None
) -> tuple[Source, dict[str, str]]:
    """A ``cameras.jsonl`` (one record per frame: ``index`` and ``camera`` or null) as predictions.

    Frame ``index`` predicts the GT id that is that number (``12``, ``00012``, ``000012``); without ``gt_ids``
    the ids are the indices. Frames without a camera are missing. Cameras are taken as given (in the video's
    pixels: evaluate with ``--width/--height`` of the video).

    Raises:
        DiscoveryError: unreadable, or no line is a frame record.
    """
    texts: dict[str, bytes] = {}
    frames = 0
    try:
        for _n, rec, _why in iter_jsonl(path):  # a line that is no frame record is passed over (cut by a kill)
            try:
                index = int(rec["index"])
            except (ValueError, TypeError, KeyError, OverflowError):  # OverflowError: "index": Infinity
                continue
            frames += 1
            cam = rec.get("camera")
            if cam is not None:
                texts[f"frame_{index}"] = json.dumps(cam).encode()
    except OSError as e:
        raise DiscoveryError(f"cannot read {path}: {e}") from None
    if not frames:
        raise DiscoveryError(
            f"{path} holds no frame records (expected the cameras.jsonl of `pitchcal video`)"
        )
    if gt_ids is None:
        preds = {name[len("frame_") :]: name for name in texts}
    else:
        preds = {g: f"frame_{int(g)}" for g in gt_ids if g.isdigit() and f"frame_{int(g)}" in texts}
    return Source(path, False, "", texts), preds
