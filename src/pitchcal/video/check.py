"""The image as the judge of stabilised video cameras.

The stabiliser (:func:`pitchcal.video.stabilise`) smooths and fills cameras from their neighbours; it never
looks at the pixels. This pass does, frame by frame, with the marking evidence of
:mod:`pitchcal.evidence`: a stabilised camera whose projected markings sit clearly worse on the frame's
marking pixels than the frame's own per-frame camera gives way to it (so stabilising never does worse than the
frames it stabilises), and a filled camera whose markings land off the frame's markings (a centre circle drawn
in the stands) is written as null instead of as a camera.

The check needs the stabilised cameras, which exist only once every frame is calibrated; to decode the video once,
the run makes each processed frame's marking evidence as it calibrates it and keeps it in an
:class:`EvidenceStore` (compressed, on disk: about 25 kB a frame at a 960 x 540 calibration frame) for
:func:`check_with_evidence`.
"""

from __future__ import annotations

import struct
import tempfile
import zlib
from collections.abc import Container, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.camera import Camera
from pitchcal.evidence import (
    MarkingEvidence,
    alignment,
    calibration_size,
    frame_evidence,
)
from pitchcal.video.records import FrameCalibration, StableFrame

__all__ = [
    "EvidenceStore",
    "ImageCheckConfig",
    "ImageCheckSummary",
    "check_evidence",
    "check_with_evidence",
    "check_with_images",
]


@dataclass(frozen=True)
class ImageCheckConfig:
    """Thresholds of the check (shares of projected marking samples on marking pixels).

    Attributes:
        margin: a stabilised camera is replaced by the frame's own camera when its share is lower by more.
        followed_margin: ... by more than this where the own camera was followed (keyframes, reason
            ``"followed"``): fitted to the frame's markings alone, a followed camera always fits them a little
            better and is no independent measurement (with ``margin`` the check put 19 of 60 followed cameras
            back into a main-camera track, and its jitter with them), but a stabilised camera this far off the
            markings is wrong (a smoother's end of shot that lags a pan: shares 0.48 and 0.09 against 0.99 on a
            synthetic pan; on the first 60 frames of six real clips the largest such gap was 0.23).
        filled_min_on_marking: a filled camera with a lower share (and ``min_samples`` in view) becomes null.
        min_samples: projected marking samples in view below which a frame shows too little pitch to judge.
    """

    margin: float = 0.05
    followed_margin: float = 0.25
    filled_min_on_marking: float = 0.25
    min_samples: int = 30


@dataclass
class ImageCheckSummary:
    """What the check changed, by frame index: frames checked, stabilised cameras replaced by the per-frame ones,
    fills dropped; and the shots whose parameter-smoothed track fitted the markings better than the ground track
    (kept). summary.json gets the counts (:meth:`to_dict`)."""

    checked_frames: list[int] = field(default_factory=list)
    replaced_frames: list[int] = field(default_factory=list)
    dropped_frames: list[int] = field(default_factory=list)
    parameter_shots: list[int] = field(default_factory=list)

    @property
    def checked(self) -> int:
        return len(self.checked_frames)

    @property
    def replaced(self) -> int:
        return len(self.replaced_frames)

    @property
    def dropped(self) -> int:
        return len(self.dropped_frames)

    def merged(self, other: ImageCheckSummary, frames: set[int], shots: set[int]) -> ImageCheckSummary:
        """This summary with its verdicts on ``frames`` (and on the ``shots``' track choice) replaced by
        ``other``'s: a check run again on some shots only."""

        def keep(mine: list[int], theirs: list[int], out: set[int]) -> list[int]:
            return sorted([i for i in mine if i not in out] + theirs)

        return ImageCheckSummary(
            keep(self.checked_frames, other.checked_frames, frames),
            keep(self.replaced_frames, other.replaced_frames, frames),
            keep(self.dropped_frames, other.dropped_frames, frames),
            keep(self.parameter_shots, other.parameter_shots, shots),
        )

    def to_dict(self) -> dict[str, Any]:
        return {"checked": self.checked, "replaced": self.replaced, "dropped": self.dropped,
                "parameter_shots": list(self.parameter_shots)}  # fmt: skip


def _share(
    camera: Camera, image_wh: tuple[int, int], ev: MarkingEvidence, calib_wh: tuple[int, int]
) -> tuple[float, int]:
    a = alignment(camera.rescaled(calib_wh, from_wh=image_wh), ev, explained=False)
    return a.on_marking, a.samples


_Shares = dict[str, tuple[float, int]]
"""A frame's shares on the marking pixels (and samples in view): ``stab``, ``alt`` (the alternative track),
``own`` (the per-frame camera)."""


def _frame_shares(
    f: StableFrame, mine: FrameCalibration | None, ev: MarkingEvidence, image_wh: tuple[int, int]
) -> _Shares:
    calib_wh = calibration_size(image_wh)
    out: _Shares = {}
    if f.camera is not None:
        out["stab"] = _share(f.camera, image_wh, ev, calib_wh)
    if f.alternative is not None and f.alternative.camera is not None:
        out["alt"] = _share(f.alternative.camera, image_wh, ev, calib_wh)
    if mine is not None and mine.camera is not None and mine.camera is not f.camera:
        out["own"] = _share(mine.camera, image_wh, ev, calib_wh)
    return out


def _pick_tracks(out: list[StableFrame], shares: dict[int, _Shares], summary: ImageCheckSummary) -> None:
    """Per shot, the alternative (parameter-smoothed) track where it fits the markings better in all than the
    ground track: switching whole shots, not frames, keeps the track smooth."""
    gain: dict[int, float] = {}
    for k, f in enumerate(out):
        sh = shares.get(k, {})
        if "stab" in sh and "alt" in sh:
            gain[f.shot] = gain.get(f.shot, 0.0) + sh["alt"][0] - sh["stab"][0]
    for shot in sorted(s for s, g in gain.items() if g > 0):
        summary.parameter_shots.append(shot)
        for k, f in enumerate(out):
            if f.shot == shot and f.alternative is not None:
                out[k] = f.alternative
                if k in shares and "alt" in shares[k]:
                    shares[k]["stab"] = shares[k]["alt"]


check_evidence = frame_evidence
"""The evidence the check judges a frame by (an (H, W, 3) uint8 BGR video frame): the marking pixels of its
calibration frame, :func:`pitchcal.evidence.frame_evidence`, as the solver's image refinement sees them."""


class EvidenceStore:
    """Marking evidence of the processed frames, appended during the one decoding pass, read back in order by
    :meth:`items`: zlib-compressed in an anonymous temp file (gone when closed or when the process ends), so a
    long video does not hold it in memory. Use as a context manager."""

    _HEAD = struct.Struct("<qfIII")  # index, threshold, height, width, compressed bytes

    def __init__(self, folder: str | Path | None = None) -> None:
        self._f = tempfile.TemporaryFile(dir=folder, prefix=".evidence-")
        self.count = 0

    def append(self, index: int, ev: MarkingEvidence) -> None:
        self.append_record(self.record(index, ev))

    @classmethod
    def record(cls, index: int, ev: MarkingEvidence) -> bytes:
        """What :meth:`append` writes for the frame ``index``: made apart, so that another thread can compress it
        (zlib releases the GIL) while the one appending goes on."""
        data = zlib.compress(np.ascontiguousarray(ev.strength, dtype=np.uint8).tobytes(), 1)
        h, w = ev.strength.shape
        return cls._HEAD.pack(index, ev.threshold, h, w, len(data)) + data

    def append_record(self, record: bytes) -> None:
        """Append a :meth:`record`."""
        self._f.write(record)
        self.count += 1

    def items(self, only: Container[int] | None = None) -> Iterator[tuple[int, MarkingEvidence]]:
        """(frame index, evidence) in the order appended; ``only``: of these frames alone, the others' records
        passed over undecompressed (the check needs the frames with a camera: on a real clip whose views are
        mostly without a pitch, decompressing every record was a fifth of the time after the last frame). The
        records are read and decompressed a few ahead in a thread of their own (zlib releases the GIL), beside the
        check that judges them."""
        from pitchcal.run import read_ahead

        return read_ahead(self._records(only), depth=4)

    def _records(self, only: Container[int] | None) -> Iterator[tuple[int, MarkingEvidence]]:
        self._f.flush()
        self._f.seek(0)
        for _ in range(self.count):
            index, thr, h, w, n = self._HEAD.unpack(self._f.read(self._HEAD.size))
            if only is not None and index not in only:
                self._f.seek(n, 1)
                continue
            strength = np.frombuffer(zlib.decompress(self._f.read(n)), dtype=np.uint8).reshape(h, w)
            yield index, MarkingEvidence(strength, float(thr))
        self._f.seek(0, 2)

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> EvidenceStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_with_images(
    frames: Sequence[StableFrame],
    results: Sequence[FrameCalibration],
    images: Iterable[tuple[int, np.ndarray]],
    image_wh: tuple[int, int],
    config: ImageCheckConfig = ImageCheckConfig(),
) -> tuple[list[StableFrame], ImageCheckSummary]:
    """Check stabilised frames against their images (module docstring).

    Args:
        frames, results: the stabiliser's output and its per-frame input, in the same order.
        images: (frame index, BGR image) pairs, in any order; frames without an image are kept as they are.
        image_wh: (W, H) of the video (the cameras' pixels).

    Returns:
        (the checked frames, what changed).
    """
    wanted = {f.index for f in frames if f.camera is not None}
    evidence = ((i, check_evidence(img)) for i, img in images if i in wanted)
    return check_with_evidence(frames, results, evidence, image_wh, config)


def check_with_evidence(
    frames: Sequence[StableFrame],
    results: Sequence[FrameCalibration],
    evidence: Iterable[tuple[int, MarkingEvidence]],
    image_wh: tuple[int, int],
    config: ImageCheckConfig = ImageCheckConfig(),
) -> tuple[list[StableFrame], ImageCheckSummary]:
    """:func:`check_with_images` on evidence already made (:func:`check_evidence`, e.g. kept in an
    :class:`EvidenceStore` while the frames were calibrated): (frame index, evidence) pairs in any order."""
    out = list(frames)
    pos = {f.index: k for k, f in enumerate(out)}
    own = {r.index: r for r in results}
    summary = ImageCheckSummary()
    shares: dict[int, _Shares] = {}
    for index, ev in evidence:
        k = pos.get(index)
        if k is not None and out[k].camera is not None:
            shares[k] = _frame_shares(out[k], own.get(index), ev, image_wh)
    _pick_tracks(out, shares, summary)
    for k, sh in sorted(shares.items()):
        f = replace(out[k], alternative=None)
        out[k] = f
        if "stab" not in sh:
            continue
        share, samples = sh["stab"]
        summary.checked_frames.append(f.index)
        if samples < config.min_samples:
            continue
        mine = own.get(f.index)
        if mine is not None and mine.camera is not None and "own" in sh and mine.camera is not f.camera:
            own_share = sh["own"][0]
            margin = config.followed_margin if mine.reason == "followed" else config.margin  # keyframes (video.follow)
            if share < own_share - margin:
                out[k] = replace(f, camera=mine.camera, confidence=mine.confidence, source="measured",
                                 reason=f"image: own camera fits better ({own_share:.2f} vs {share:.2f} on markings)")  # fmt: skip
                summary.replaced_frames.append(f.index)
                continue
        if f.source == "filled" and share < config.filled_min_on_marking:
            out[k] = replace(f, camera=None, confidence=0.0, source="none",
                             reason=f"image: filled camera off the markings ({share:.2f} on markings)")  # fmt: skip
            summary.dropped_frames.append(f.index)
    return out, summary
