"""The one atomic writer (pitchcal._io): unique temporary files, nothing left behind by a failed write."""

from __future__ import annotations

import stat
import threading
from pathlib import Path

import pytest

from pitchcal._io import atomic_path, atomic_write


def test_atomic_write_bytes_and_text(tmp_path: Path) -> None:
    atomic_write(tmp_path / "sub" / "a.bin", b"\x00\x01")
    atomic_write(tmp_path / "b.txt", "héllo")
    assert (tmp_path / "sub" / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.txt").read_text(encoding="utf-8") == "héllo"
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt", "sub"]


def test_two_writers_of_one_path_do_not_collide(tmp_path: Path) -> None:
    """Each writer has its own temporary file: both finish, the file is one of them whole, nothing is left."""
    out = tmp_path / "shared.json"
    inside = threading.Barrier(2)
    names: list[Path] = []

    def write(text: str) -> None:
        with atomic_path(out) as tmp:
            names.append(tmp)
            tmp.write_text(text)
            inside.wait(timeout=10)  # both temporary files exist at once

    texts = ["a" * 10_000, "b" * 20_000]
    threads = [threading.Thread(target=write, args=(t,)) for t in texts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(names)) == 2
    assert out.read_text() in texts
    assert [p.name for p in tmp_path.iterdir()] == ["shared.json"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    out = tmp_path / "cameras.jsonl"
    atomic_write(out, "old\n")
    with pytest.raises(RuntimeError, match="encoder died"), atomic_path(out) as tmp:
        tmp.write_text("half a fi")
        raise RuntimeError("encoder died")
    assert out.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["cameras.jsonl"]


def test_a_failed_encode_leaves_nothing(tmp_path: Path) -> None:
    """``atomic_write`` of something that is not bytes or text fails before touching the destination."""
    out = tmp_path / "x.json"
    atomic_write(out, "{}")
    with pytest.raises(TypeError):
        atomic_write(out, 12)  # type: ignore[arg-type]
    assert out.read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_atomic_path_keeps_a_suffix_for_writers_that_pick_the_format_by_name(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "a.png", suffix=".tmp.png") as tmp:
        assert tmp.name.startswith(".a.png.") and tmp.name.endswith(".tmp.png")
        tmp.write_bytes(b"png")
    assert (tmp_path / "a.png").read_bytes() == b"png"


def test_weights_files_are_readable_by_all(tmp_path: Path) -> None:
    """safetensors writes its own file in the temp's place: the weights still end up 0644, like every output."""
    import torch

    from pitchcal.models.checkpoint import save_weights

    save_weights(tmp_path / "w.safetensors", torch.nn.Linear(2, 2), {"model": {}})
    assert stat.S_IMODE((tmp_path / "w.safetensors").stat().st_mode) == 0o644


def test_the_one_jsonl_reader_and_its_two_policies(tmp_path):
    """A cut last line, a non-object line and a bad byte: skipped by ``skip`` (a resume file), named with their
    line number by ``raise`` (a user's input); ``iter_jsonl`` gives every line's fate to readers of their own."""
    from pitchcal._io import JsonlError, iter_jsonl, read_jsonl

    p = tmp_path / "r.jsonl"
    p.write_bytes(b'{"id": 1}\n\n[1, 2]\n{"id": "\xff"}\n{"id": 3, "cut')
    assert [r["id"] for r in read_jsonl(p)] == [1, "\ufffd"]
    lines = list(iter_jsonl(p))
    assert [n for n, _, _ in lines] == [1, 3, 4, 5]
    assert lines[1][1] == [1, 2] and lines[3][1] is None and lines[3][2].startswith("not JSON")
    with pytest.raises(JsonlError, match=r"r\.jsonl:3: not a JSON object"):
        read_jsonl(p, bad_lines="raise")
    with pytest.raises(ValueError):
        read_jsonl(p, bad_lines="ignore")
