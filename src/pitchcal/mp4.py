"""Fast-start mp4s: move the index (``moov``) in front of the media data (``mdat``), in pure Python.

OpenCV's ``VideoWriter`` (FFmpeg's mp4 muxer without ``+faststart``) writes ``ftyp``, ``mdat`` and then ``moov``,
the sample tables that say where every frame is. An mp4 cut short (a copy or a download interrupted, a disk full)
then has no index and cannot be opened at all. With ``moov`` first, the decoder knows every frame's place before
reading any, and a truncated file still decodes all the frames whose data is complete.

:func:`faststart` rewrites a file that way: it parses the top-level atoms (boxes), moves ``moov`` in front of the
first ``mdat`` and adds the size of ``moov`` to every chunk offset inside it (``stco`` 32-bit tables, or ``co64``;
32-bit tables that would overflow are widened to ``co64``). The media data is copied, not loaded, so large files
are fine. Output is written to a temp file and renamed (atomic). Standard library only.
"""

from __future__ import annotations

import logging
import shutil
import struct
from dataclasses import dataclass
from pathlib import Path

from pitchcal._io import atomic_path

log = logging.getLogger(__name__)

__all__ = [
    "Atom",
    "Mp4Error",
    "complete_video_frames",
    "faststart",
    "is_faststart",
    "read_atoms",
    "video_sample_ranges",
]

# atoms whose payload is a list of atoms, on the path from moov to the chunk-offset tables
CONTAINERS = frozenset(
    {b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"mvex", b"moof", b"traf"}
)
_COPY_CHUNK = 1 << 20


class Mp4Error(ValueError):
    """The file is not an mp4 this module can rewrite (bad atom sizes, no moov, a compressed moov...)."""


@dataclass(frozen=True)
class Atom:
    """A top-level atom: its type, where it starts in the file, its total size and its header size (8 or 16)."""

    kind: bytes
    offset: int
    size: int
    header: int

    @property
    def end(self) -> int:
        return self.offset + self.size


def read_atoms(path: str | Path, allow_truncated: bool = False) -> list[Atom]:
    """The top-level atoms of an mp4 file, in file order.

    Args:
        allow_truncated: keep an atom that runs past the end of the file (its ``size`` is what its header says;
            compare ``end`` with the file size) and stop there, instead of raising.

    Raises:
        Mp4Error: an atom size that does not fit the file (truncated or not an mp4).
    """
    p = Path(path)
    total = p.stat().st_size
    atoms: list[Atom] = []
    with open(p, "rb") as f:
        pos = 0
        while pos < total:
            f.seek(pos)
            head = f.read(8)
            if len(head) < 8:
                if allow_truncated:
                    break
                raise Mp4Error(f"{p}: {total - pos} stray bytes at offset {pos}")
            size, kind = struct.unpack(">I4s", head)
            hdr = 8
            if size == 1:  # 64-bit size follows the type
                ext = f.read(8)
                if len(ext) < 8:
                    if allow_truncated:
                        break
                    raise Mp4Error(f"{p}: atom {kind!r} at {pos} is cut in its header")
                (size,) = struct.unpack(">Q", ext)
                hdr = 16
            elif size == 0:  # extends to the end of the file
                size = total - pos
            if size < hdr or (pos + size > total and not allow_truncated):
                raise Mp4Error(f"{p}: atom {kind!r} at offset {pos} has size {size} (file is {total} bytes)")
            atoms.append(Atom(kind, pos, size, hdr))
            pos += size
    return atoms


def _children(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, payload) of the boxes in ``data`` (a container's payload); stops at a malformed box."""
    out = []
    pos, n = 0, len(data)
    while pos + 8 <= n:
        size, kind = struct.unpack_from(">I4s", data, pos)
        hdr = 8
        if size == 1 and pos + 16 <= n:
            (size,) = struct.unpack_from(">Q", data, pos + 8)
            hdr = 16
        elif size == 0:
            size = n - pos
        if size < hdr or pos + size > n:
            break
        out.append((kind, data[pos + hdr : pos + size]))
        pos += size
    return out


def _child(data: bytes, kind: bytes) -> bytes | None:
    return next((p for k, p in _children(data) if k == kind), None)


def video_sample_ranges(path: str | Path) -> list[tuple[int, int]] | None:
    """(file offset, size) of every sample (frame) of the first video track, in decoding order.

    Read from ``moov`` (``stsz``, ``stsc``, ``stco``/``co64``); works on a truncated file as long as its
    ``moov`` is complete (a fast-start file cut inside ``mdat``). None when there is no such track or index.
    """
    try:
        atoms = read_atoms(path, allow_truncated=True)
    except (OSError, Mp4Error):
        return None
    total = Path(path).stat().st_size
    moov = next((a for a in atoms if a.kind == b"moov" and a.end <= total), None)
    if moov is None:
        return None
    with open(path, "rb") as f:
        f.seek(moov.offset + moov.header)
        payload = f.read(moov.size - moov.header)
    for kind, trak in _children(payload):
        if kind != b"trak":
            continue
        mdia = _child(trak, b"mdia")
        hdlr = _child(mdia, b"hdlr") if mdia is not None else None
        if hdlr is None or len(hdlr) < 12 or hdlr[8:12] != b"vide":
            continue
        minf = _child(mdia, b"minf") if mdia is not None else None
        stbl = _child(minf, b"stbl") if minf is not None else None
        if stbl is None:
            return None
        try:
            return _sample_ranges(stbl)
        except (struct.error, Mp4Error):
            return None
    return None


def _sample_ranges(stbl: bytes) -> list[tuple[int, int]]:
    stsz, stsc = _child(stbl, b"stsz"), _child(stbl, b"stsc")
    co = _child(stbl, b"stco")
    width = 4
    if co is None:
        co, width = _child(stbl, b"co64"), 8
    if stsz is None or stsc is None or co is None:
        raise Mp4Error("sample tables missing")
    uniform, count = struct.unpack_from(">II", stsz, 4)
    sizes = [uniform] * count if uniform else list(struct.unpack_from(f">{count}I", stsz, 12))
    (n_chunks,) = struct.unpack_from(">I", co, 4)
    chunk_off = struct.unpack_from(f">{n_chunks}{'I' if width == 4 else 'Q'}", co, 8)
    (n_runs,) = struct.unpack_from(">I", stsc, 4)
    runs = [struct.unpack_from(">III", stsc, 8 + 12 * k) for k in range(n_runs)]  # first chunk, samples, desc
    out: list[tuple[int, int]] = []
    s = 0
    for r, (first, per_chunk, _desc) in enumerate(runs):
        last = runs[r + 1][0] - 1 if r + 1 < len(runs) else n_chunks
        for chunk in range(first, last + 1):
            if chunk - 1 >= n_chunks:
                raise Mp4Error("stsc names a chunk stco does not have")
            off = chunk_off[chunk - 1]
            for _ in range(per_chunk):
                if s >= len(sizes):
                    return out
                out.append((off, sizes[s]))
                off += sizes[s]
                s += 1
    return out


def complete_video_frames(path: str | Path) -> tuple[int, int] | None:
    """(frames whose data lies wholly in the file, frames the index lists) for the first video track.

    Frames are counted from the start in decoding order up to the first incomplete one. None when the file has
    no readable mp4 index (not an mp4, or its ``moov`` is missing: an mp4 cut before its end that was not
    fast-start).
    """
    ranges = video_sample_ranges(path)
    if ranges is None:
        return None
    total = Path(path).stat().st_size
    n = 0
    for off, size in ranges:
        if off + size > total:
            break
        n += 1
    return n, len(ranges)


def is_faststart(path: str | Path) -> bool:
    """True when ``moov`` comes before the first ``mdat`` (or there is no ``mdat``)."""
    atoms = read_atoms(path)
    kinds = [a.kind for a in atoms]
    if b"moov" not in kinds:
        return False
    return b"mdat" not in kinds or kinds.index(b"moov") < kinds.index(b"mdat")


def _box(kind: bytes, payload: bytes) -> bytes:
    size = 8 + len(payload)
    if size < 2**32:
        return struct.pack(">I4s", size, kind) + payload
    return struct.pack(">I4sQ", 1, kind, size + 8) + payload


def _rewrite_boxes(data: bytes, shift: _Shift, widen: bool) -> bytes:
    """Rebuild a sequence of boxes, descending into containers, with the chunk offsets shifted."""
    out = bytearray()
    pos = 0
    n = len(data)
    while pos < n:
        if n - pos < 8:
            raise Mp4Error(f"stray {n - pos} bytes inside moov")
        size, kind = struct.unpack_from(">I4s", data, pos)
        hdr = 8
        if size == 1:
            if n - pos < 16:
                raise Mp4Error(f"box {kind!r} cut in its header inside moov")
            (size,) = struct.unpack_from(">Q", data, pos + 8)
            hdr = 16
        elif size == 0:
            size = n - pos
        if size < hdr or pos + size > n:
            raise Mp4Error(f"box {kind!r} inside moov has size {size} (room for {n - pos})")
        payload = data[pos + hdr : pos + size]
        if kind == b"cmov":
            raise Mp4Error("compressed moov (cmov) is not supported")
        if kind in CONTAINERS:
            out += _box(kind, _rewrite_boxes(payload, shift, widen))
        elif kind in (b"stco", b"co64"):
            out += _rewrite_offsets(kind, payload, shift, widen)
        else:
            out += data[pos : pos + size]
        pos += size
    return bytes(out)


@dataclass(frozen=True)
class _Shift:
    """Where a byte of the old file lands in the new one: the atoms from ``insert_at`` to the old moov move down
    by the new moov's size; those after the old moov by the difference of the two moov sizes."""

    insert_at: int
    moov_start: int
    moov_end: int
    new_size: int

    def __call__(self, off: int) -> int:
        if off < self.insert_at:
            return off
        if off < self.moov_start:
            return off + self.new_size
        if off >= self.moov_end:
            return off + self.new_size - (self.moov_end - self.moov_start)
        raise Mp4Error(f"a chunk offset ({off}) points inside moov")


def _rewrite_offsets(kind: bytes, payload: bytes, shift: _Shift, widen: bool) -> bytes:
    if len(payload) < 8:
        raise Mp4Error(f"{kind.decode()} box too short")
    vflags = payload[:4]
    (count,) = struct.unpack_from(">I", payload, 4)
    width = 4 if kind == b"stco" else 8
    if len(payload) < 8 + width * count:
        raise Mp4Error(f"{kind.decode()} box holds {count} entries but has room for fewer")
    fmt = f">{count}{'I' if width == 4 else 'Q'}"
    offsets = [shift(o) for o in struct.unpack_from(fmt, payload, 8)]
    if kind == b"stco" and not widen:
        if offsets and max(offsets) >= 2**32:
            raise _NeedsWidening
        return _box(b"stco", vflags + struct.pack(f">I{count}I", count, *offsets))
    return _box(b"co64", vflags + struct.pack(f">I{count}Q", count, *offsets))


class _NeedsWidening(Exception):
    """A 32-bit chunk offset table would overflow after the shift."""


def faststart(src: str | Path, dst: str | Path | None = None) -> bool:
    """Rewrite ``src`` with ``moov`` before ``mdat`` into ``dst`` (default: ``src`` itself, replaced atomically).

    Returns:
        True when the file was rewritten; False when it already was fast-start (``dst``, if another path, is
        then a plain copy).

    Raises:
        Mp4Error: not an mp4 with a readable ``moov`` (the source is left untouched).
    """
    src = Path(src)
    dst = Path(dst) if dst is not None else src
    atoms = read_atoms(src)
    kinds = [a.kind for a in atoms]
    if b"moov" not in kinds:
        raise Mp4Error(f"{src}: no moov atom (not an mp4, or cut before its index)")
    if kinds.count(b"moov") > 1:
        raise Mp4Error(f"{src}: several moov atoms")
    moov = atoms[kinds.index(b"moov")]
    first_mdat = next((i for i, k in enumerate(kinds) if k == b"mdat"), None)
    if first_mdat is None or kinds.index(b"moov") < first_mdat:
        if dst != src:
            _atomic_copy(src, dst, [(0, src.stat().st_size)], b"")
        return False
    insert_at = atoms[first_mdat].offset
    with open(src, "rb") as f:
        f.seek(moov.offset + moov.header)
        payload = f.read(moov.size - moov.header)
    if len(payload) != moov.size - moov.header:
        raise Mp4Error(f"{src}: moov cut short")

    def build(widen: bool) -> bytes:
        size = moov.size
        for _ in range(4):  # the new size changes the shift only when headers or tables change width
            new = _box(
                b"moov", _rewrite_boxes(payload, _Shift(insert_at, moov.offset, moov.end, size), widen)
            )
            if len(new) == size:
                return new
            size = len(new)
        raise Mp4Error(f"{src}: moov size does not settle")

    try:
        new_moov = build(widen=False)
    except _NeedsWidening:
        new_moov = build(widen=True)
    ranges = [(a.offset, a.size) for a in atoms if a.offset < insert_at]
    tail = [(a.offset, a.size) for a in atoms if a.offset >= insert_at and a.kind != b"moov"]
    _atomic_copy(src, dst, ranges, new_moov, tail)
    log.debug("%s: moov (%d bytes) moved before mdat", dst, len(new_moov))
    return True


def _atomic_copy(
    src: Path,
    dst: Path,
    head: list[tuple[int, int]],
    insert: bytes,
    tail: list[tuple[int, int]] | None = None,
) -> None:
    """Write the ``head`` byte ranges of ``src``, then ``insert``, then the ``tail`` ranges, to ``dst`` atomically."""
    with atomic_path(dst, suffix=".faststart.tmp") as tmp:
        with open(src, "rb") as fin, open(tmp, "wb") as fout:
            for off, size in head:
                _copy_range(fin, fout, off, size)
            fout.write(insert)
            for off, size in tail or []:
                _copy_range(fin, fout, off, size)
        shutil.copymode(src, tmp)


def _copy_range(fin: object, fout: object, off: int, size: int) -> None:
    fin.seek(off)  # type: ignore[attr-defined]
    left = size
    while left > 0:
        buf = fin.read(min(_COPY_CHUNK, left))  # type: ignore[attr-defined]
        if not buf:
            raise Mp4Error(f"unexpected end of file at {off + size - left}")
        fout.write(buf)  # type: ignore[attr-defined]
        left -= len(buf)
