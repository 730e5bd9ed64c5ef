"""A full or read-only output folder: one ``error:`` line, exit EXIT_IO (74), nothing half-written (no temporary
file, earlier files as they were). Mocked ENOSPC everywhere; a real full / read-only tmpfs where this user may
mount one."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pitchcal._io import atomic_write, is_disk_error, open_append
from pitchcal.cli import app
from pitchcal.cli.app import EXIT_IO

DATA = Path(__file__).resolve().parent / "data"
GT = DATA / "sn22" / "gt"


def run(*args: object) -> tuple[int, str]:
    res = CliRunner().invoke(app, [str(a) for a in args])
    return res.exit_code, res.output


def one_error_line(output: str, *needles: str) -> str:
    """The output's one ``error:`` line (no traceback; a progress bar's line may come before it)."""
    lines = [line for line in output.splitlines() if line.startswith("error")]
    assert "Traceback" not in output and 'File "' not in output, output
    assert len(lines) == 1, output
    for n in needles:
        assert n in lines[0], (n, output)
    return lines[0]


def files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path (temporary ``.<name>.<random>.tmp`` files included)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def no_temporaries(folder: Path) -> None:
    """No temporary file of :mod:`pitchcal._io` is left, and every JSON file parses (none was cut)."""
    left = [p.name for p in folder.rglob(".*") if p.is_file() and p.name not in (".synth-run", ".pitchcal.lock")]
    assert left == [], left
    for p in folder.rglob("*.json"):
        json.loads(p.read_text())


def _full_disk_after(monkeypatch: pytest.MonkeyPatch, n_ok: int) -> None:
    """The disk fills up after ``n_ok`` files were committed: every later fsync raises ENOSPC."""
    real, calls = os.fsync, [0]

    def fsync(fd: int) -> None:
        calls[0] += 1
        if calls[0] > n_ok:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)


def test_open_append_cuts_a_partial_last_line(tmp_path: Path) -> None:
    log = tmp_path / "results.jsonl"
    log.write_text('{"id": "a"}\n{"id": "b", "fou')  # a run killed mid-line
    with open_append(log) as f:
        f.write('{"id": "c"}\n')
    assert log.read_text() == '{"id": "a"}\n{"id": "c"}\n'
    log.write_bytes(b"x" * 200_000)  # one long cut line and nothing before it
    with open_append(log) as f:
        f.write("y\n")
    assert log.read_text() == "y\n"
    with open_append(tmp_path / "new" / "raw.jsonl") as f:  # created with its folder
        f.write("z\n")


def test_atomic_write_on_a_full_disk_keeps_the_old_file_and_names_it(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "summary.json"
    target.write_text("old")
    _full_disk_after(monkeypatch, 0)
    with pytest.raises(OSError) as info:
        atomic_write(target, "new" * 1000)
    assert is_disk_error(info.value) and info.value.filename == str(target)
    assert target.read_text() == "old" and files(tmp_path) == {"summary.json": b"old"}


@pytest.mark.parametrize("n_ok", [0, 3])
def test_calibrate_annotations_on_a_full_disk(tmp_path: Path, monkeypatch, n_ok: int) -> None:
    """The disk fills up at once or after three cameras: exit 74 and one line, every file whole."""
    out = tmp_path / "o"
    _full_disk_after(monkeypatch, n_ok)
    code, output = run("calibrate-annotations", "--annotations", GT, "--out", out)
    assert code == EXIT_IO, output
    one_error_line(output, "no space left on the device", str(out))
    no_temporaries(out)
    cams = sorted(out.glob("camera_*.json"))
    assert len(cams) == n_ok and not (out / "summary.json").exists()
    for c in cams:
        from pitchcal.camera import Camera

        Camera.from_json(c)  # whole


def test_synth_on_a_full_disk(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "split"
    _full_disk_after(monkeypatch, 2)
    code, output = run("synth", "--n", "3", "--width", "96", "--height", "54", "--out", out)
    assert code == EXIT_IO, output
    one_error_line(output, "no space left on the device")
    no_temporaries(out)


# ------------------------------------------------------------------------------- real file systems (root only)


@contextlib.contextmanager
def _tmpfs(where: Path, options: str) -> Iterator[Path]:
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


needs_root = pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="mounting needs root")


@needs_root
def test_a_real_full_tmpfs(tmp_path: Path) -> None:
    """A 64 KiB tmpfs, nearly full before the run: the cameras that fit are whole, the rest is one error."""
    with _tmpfs(tmp_path / "m", "size=64k") as m:
        out = m / "o"
        out.mkdir()
        with contextlib.suppress(OSError), open(m / "filler", "wb") as f:
            f.write(b"\0" * (60 * 1024))
        code, output = run("calibrate-annotations", "--annotations", GT, "--out", out)
        assert code == EXIT_IO, output
        one_error_line(output, "no space left on the device")
        no_temporaries(out)
        from pitchcal.camera import Camera

        for c in out.glob("camera_*.json"):
            Camera.from_json(c)


@needs_root
@pytest.mark.parametrize("command", ["calibrate-annotations", "synth"])
def test_a_read_only_output_folder(tmp_path: Path, command: str) -> None:
    with _tmpfs(tmp_path / "m", "size=64k") as m:
        (m / "o").mkdir()
        (m / "o" / "results.jsonl").write_text("{}\n")
        subprocess.run(["mount", "-o", "remount,ro", str(m)], check=True)
        before = files(m / "o")
        args = {"calibrate-annotations": ["calibrate-annotations", "--annotations", GT],
                "synth": ["synth", "--n", "2", "--width", "96", "--height", "54"]}[command]  # fmt: skip
        code, output = run(*args, "--out", m / "o")
        assert code == EXIT_IO, output
        one_error_line(output, "read-only", str(m / "o"))
        assert files(m / "o") == before


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write a 0555 folder")
def test_a_folder_without_write_permission(tmp_path: Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    out.chmod(0o555)
    try:
        code, output = run("calibrate-annotations", "--annotations", GT, "--out", out)
        assert code == EXIT_IO, output
        one_error_line(output, "permission denied", str(out))
        assert files(out) == {}
    finally:
        out.chmod(0o755)
