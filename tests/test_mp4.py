"""Fast-start mp4 rewriting: atoms, chunk offsets, and what a cut-short file still decodes."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from _video_helpers import WH, gt_sequence, read_stamp, render, stamp
from pitchcal.mp4 import (
    Mp4Error,
    _rewrite_boxes,
    _Shift,
    complete_video_frames,
    faststart,
    is_faststart,
    read_atoms,
    video_sample_ranges,
)


def box(kind: bytes, payload: bytes, large: bool = False) -> bytes:
    if large:
        return struct.pack(">I4sQ", 1, kind, 16 + len(payload)) + payload
    return struct.pack(">I4s", 8 + len(payload), kind) + payload


def full(kind: bytes, body: bytes) -> bytes:
    return box(kind, b"\0\0\0\0" + body)


def synthetic_mp4(
    sizes: list[int], per_chunk: list[int], co64: bool = False, large_mdat: bool = False, seed: int = 0
) -> tuple[bytes, list[bytes]]:
    """A minimal mp4 (ftyp, free, mdat, moov with one video trak), samples of random bytes in chunks.

    Returns:
        (file bytes, the samples' bytes in order).
    """
    rng = np.random.default_rng(seed)
    samples = [rng.integers(0, 256, n, dtype=np.uint8).tobytes() for n in sizes]
    head = box(b"ftyp", b"isom\0\0\2\0isomiso2mp41") + box(b"free", b"")
    mdat_hdr = 16 if large_mdat else 8
    pos = len(head) + mdat_hdr
    chunk_offsets, s = [], 0
    for n in per_chunk:
        chunk_offsets.append(pos)
        pos += sum(sizes[s : s + n])
        s += n
    assert s == len(sizes)
    mdat = box(b"mdat", b"".join(samples), large=large_mdat)
    stsz = full(b"stsz", struct.pack(f">II{len(sizes)}I", 0, len(sizes), *sizes))
    runs, prev = [], None
    for k, n in enumerate(per_chunk):
        if n != prev:
            runs.append((k + 1, n, 1))
            prev = n
    stsc = full(b"stsc", struct.pack(">I", len(runs)) + b"".join(struct.pack(">III", *r) for r in runs))
    if co64:
        co = full(b"co64", struct.pack(f">I{len(chunk_offsets)}Q", len(chunk_offsets), *chunk_offsets))
    else:
        co = full(b"stco", struct.pack(f">I{len(chunk_offsets)}I", len(chunk_offsets), *chunk_offsets))
    stbl = box(b"stbl", full(b"stsd", struct.pack(">I", 0)) + stsz + stsc + co)
    hdlr = full(b"hdlr", b"\0\0\0\0vide" + b"\0" * 12 + b"VideoHandler\0")
    trak = box(b"trak", full(b"tkhd", b"\0" * 80) + box(b"mdia", hdlr + box(b"minf", stbl)))
    moov = box(b"moov", full(b"mvhd", b"\0" * 96) + trak + box(b"udta", box(b"meta", b"x" * 5)))
    return head + mdat + moov, samples


def samples_of(path) -> list[bytes]:
    data = path.read_bytes()
    ranges = video_sample_ranges(path)
    assert ranges is not None
    return [data[o : o + n] for o, n in ranges]


@pytest.mark.parametrize(
    "co64,large_mdat", [(False, False), (True, False), (False, True)], ids=["stco", "co64", "64-bit mdat"]
)
def test_faststart_moves_moov_and_patches_offsets(tmp_path, co64, large_mdat):
    sizes = [300, 17, 5000, 1, 256, 999, 40]
    data, samples = synthetic_mp4(sizes, [2, 2, 1, 2], co64=co64, large_mdat=large_mdat)
    src = tmp_path / "a.mp4"
    src.write_bytes(data)
    assert samples_of(src) == samples  # the fixture's own tables are right
    assert not is_faststart(src)
    dst = tmp_path / "b.mp4"
    assert faststart(src, dst) is True
    assert src.read_bytes() == data  # the source is untouched
    kinds = [a.kind for a in read_atoms(dst)]
    assert kinds == [b"ftyp", b"free", b"moov", b"mdat"] and is_faststart(dst)
    assert dst.stat().st_size == len(data)
    assert samples_of(dst) == samples  # every offset moved by exactly the moov size
    moov = read_atoms(src)[-1]
    old = [o for o, _ in video_sample_ranges(src)]
    new = [o for o, _ in video_sample_ranges(dst)]
    assert all(n - o == moov.size for o, n in zip(old, new, strict=True))
    # already fast-start: nothing to do, the bytes stay
    before = dst.read_bytes()
    assert faststart(dst) is False and dst.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mp4", "b.mp4"]  # no temp file left


def test_faststart_in_place_and_data_after_moov(tmp_path):
    # a second mdat after moov keeps its place relative to the end; offsets into it move by (new - old) = 0
    data, samples = synthetic_mp4([100, 200, 300], [3])
    extra = box(b"free", b"z" * 33)
    p = tmp_path / "c.mp4"
    p.write_bytes(data + extra)
    assert faststart(p) is True
    assert [a.kind for a in read_atoms(p)] == [b"ftyp", b"free", b"moov", b"mdat", b"free"]
    assert samples_of(p) == samples and p.read_bytes().endswith(extra)


def test_offset_table_widens_to_co64_when_it_would_overflow():
    near = 2**32 - 100
    stco = full(b"stco", struct.pack(">III", 2, 40, near))
    payload = box(b"stbl", stco)
    shift = _Shift(insert_at=36, moov_start=2**32, moov_end=2**32 + 500, new_size=500)
    from pitchcal.mp4 import _NeedsWidening

    with pytest.raises(_NeedsWidening):
        _rewrite_boxes(payload, shift, widen=False)
    out = _rewrite_boxes(payload, shift, widen=True)
    size, kind = struct.unpack_from(">I4s", out, 8)
    assert kind == b"co64" and size == 8 + 8 + 2 * 8
    assert struct.unpack_from(">QQ", out, 24) == (540, near + 500)
    assert struct.unpack_from(">I", out)[0] == len(out)  # the container's size follows


def test_not_an_mp4_is_an_error_and_left_alone(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"\0\0\0\x10" + b"junk" * 20)
    with pytest.raises(Mp4Error):
        faststart(p)
    no_moov = tmp_path / "y.mp4"
    no_moov.write_bytes(box(b"ftyp", b"isom") + box(b"mdat", b"a" * 50))
    with pytest.raises(Mp4Error, match="no moov"):
        faststart(no_moov)
    assert complete_video_frames(no_moov) is None and complete_video_frames(p) is None
    cut = tmp_path / "z.mp4"
    cut.write_bytes((box(b"ftyp", b"isom") + box(b"mdat", b"a" * 50))[:40])
    with pytest.raises(Mp4Error):
        read_atoms(cut)
    assert [a.kind for a in read_atoms(cut, allow_truncated=True)] == [b"ftyp", b"mdat"]


@pytest.fixture(scope="module")
def opencv_mp4(tmp_path_factory):
    """An mp4 as OpenCV writes it (moov last), 16 stamped frames, and the frames it decodes to."""
    cams, _ = gt_sequence(8)
    path = tmp_path_factory.mktemp("cv") / "cv.mp4"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), 25, WH)
    for i, c in enumerate(cams):
        w.write(stamp(render(c, seed=i), i))
    w.release()
    return path, _decode(path)


def _decode(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        out.append(img)
    cap.release()
    return out


def test_opencv_mp4_made_faststart_decodes_the_same(tmp_path, opencv_mp4):
    path, frames = opencv_mp4
    assert len(frames) == 16 and not is_faststart(path)
    fs = tmp_path / "fs.mp4"
    assert faststart(path, fs)
    assert is_faststart(fs) and complete_video_frames(fs) == (16, 16)
    again = _decode(fs)
    assert len(again) == 16 and all(np.array_equal(a, b) for a, b in zip(frames, again, strict=True))


@pytest.mark.parametrize("share", [0.35, 0.6, 0.9])
def test_cut_faststart_mp4_decodes_its_complete_frames(tmp_path, opencv_mp4, share):
    path, frames = opencv_mp4
    fs = tmp_path / "fs.mp4"
    faststart(path, fs)
    data = fs.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * share)])
    n, total = complete_video_frames(cut)
    assert total == 16 and 0 < n < 16
    decoded = _decode(cut)
    # OpenCV decodes every complete frame exactly, then at most one damaged frame (the one the cut goes through)
    assert n <= len(decoded) <= n + 1
    assert all(np.array_equal(a, b) for a, b in zip(frames[:n], decoded[:n], strict=True))
    assert [read_stamp(x) for x in decoded[:n]] == list(range(n))
    # the same file not made fast-start cannot be opened at all once cut
    plain = tmp_path / "plain.mp4"
    plain.write_bytes(path.read_bytes()[: int(len(data) * share)])
    cap = cv2.VideoCapture(str(plain))
    assert not cap.isOpened()
    cap.release()


def test_every_track_is_shifted(tmp_path):
    """A second (sound) track's chunk offsets move too; the video track is found by its handler."""
    from pitchcal.mp4 import _child, _children

    data, samples = synthetic_mp4([120, 80, 60], [1, 2])
    atoms = {}
    pos = 0
    while pos < len(data):
        size, kind = struct.unpack_from(">I4s", data, pos)
        atoms[kind] = data[pos : pos + size]
        pos += size
    moov_payload = atoms[b"moov"][8:]
    trak = next(p for k, p in _children(moov_payload) if k == b"trak")
    sound = trak.replace(b"vide", b"soun")
    # the sound track points at the same first chunk (offset values are what matters here)
    moov = box(b"moov", box(b"trak", sound) + moov_payload)
    src = tmp_path / "two.mp4"
    src.write_bytes(data[: len(data) - len(atoms[b"moov"])] + moov)
    assert samples_of(src) == samples  # the video track is the second trak here

    def offsets(path):
        atoms_ = read_atoms(path)
        m = next(a for a in atoms_ if a.kind == b"moov")
        payload = path.read_bytes()[m.offset + m.header : m.end]
        out = []
        for k, t in _children(payload):
            if k == b"trak":
                stbl = _child(_child(_child(t, b"mdia"), b"minf"), b"stbl")
                co = _child(stbl, b"stco")
                (n,) = struct.unpack_from(">I", co, 4)
                out.append(struct.unpack_from(f">{n}I", co, 8))
        return out, m.size

    before, moov_size = offsets(src)
    dst = tmp_path / "fs.mp4"
    assert faststart(src, dst)
    after, _ = offsets(dst)
    assert len(after) == 2 and all(
        all(b - a == moov_size for a, b in zip(t0, t1, strict=True))
        for t0, t1 in zip(before, after, strict=True)
    )
    assert samples_of(dst) == samples
