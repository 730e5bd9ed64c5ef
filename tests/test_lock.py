"""One writer per output folder (pitchcal._lock): a second process is refused at once, a dead owner's lock is taken
over, the lock goes away with its owner however it ends. Tested with real processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pitchcal._lock import LOCK_NAME, OutputBusy, OutputLock, read_owner
from pitchcal.cli.app import EXIT_BUSY

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}

HOLD = """
import sys, time
from pitchcal._lock import OutputLock
with OutputLock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def _holder(folder: Path, seconds: float = 60.0) -> subprocess.Popen[str]:
    """A process that holds ``folder``'s lock for ``seconds`` (returns once it holds it)."""
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), str(seconds)], stdout=subprocess.PIPE,
                         text=True, env=ENV)  # fmt: skip
    assert p.stdout is not None and p.stdout.readline().strip() == "held"
    return p


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    code = "from pitchcal.cli import main; main()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=ENV,
                          timeout=timeout)  # fmt: skip


def test_lock_records_owner_and_is_removed_on_release(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with OutputLock(out):
        owner = read_owner(out)
        assert owner is not None and owner["pid"] == os.getpid() and owner["host"]
        with OutputLock(out):  # re-entrant in one process
            pass
        assert (out / LOCK_NAME).exists()
    assert not (out / LOCK_NAME).exists()


def test_second_process_is_refused_and_lock_freed_when_holder_ends(tmp_path: Path) -> None:
    p = _holder(tmp_path, 60)
    try:
        with pytest.raises(OutputBusy, match=f"pid {p.pid}"):
            OutputLock(tmp_path).acquire()
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(10)
    with OutputLock(tmp_path):  # SIGTERM of the holder: its lock is gone
        assert read_owner(tmp_path)["pid"] == os.getpid()  # type: ignore[index]


def test_stale_lock_of_a_killed_process_is_taken_over(tmp_path: Path) -> None:
    p = _holder(tmp_path, 60)
    p.kill()  # SIGKILL: no clean-up ran, the file stays with the dead pid
    p.wait(10)
    assert read_owner(tmp_path)["pid"] == p.pid  # type: ignore[index]
    with OutputLock(tmp_path):
        assert read_owner(tmp_path)["pid"] == os.getpid()  # type: ignore[index]


def test_forked_child_does_not_keep_the_lock(tmp_path: Path) -> None:
    """A worker forked by the owner must not keep the folder locked after the owner is gone."""
    code = """
import os, sys, time
from pitchcal._lock import OutputLock
lock = OutputLock(sys.argv[1]).acquire()
if os.fork() == 0:
    time.sleep(30); os._exit(0)
print("held", flush=True)
time.sleep(60)
"""
    p = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True, env=ENV)
    assert p.stdout is not None and p.stdout.readline().strip() == "held"
    with pytest.raises(OutputBusy):
        OutputLock(tmp_path).acquire()
    p.kill()
    p.wait(10)
    # the orphaned child (still sleeping) holds nothing: it closed its copy right after the fork, which under a
    # heavy load it may not have been scheduled to run yet; give it a few seconds, far less than its 30 s sleep
    deadline = time.monotonic() + 10
    while True:
        try:
            with OutputLock(tmp_path):
                break
        except OutputBusy:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["calibrate", "synth", "video"])
def test_second_run_on_a_busy_out_exits_at_once(tmp_path: Path, command: str) -> None:
    """The first run's files stay as they were; one error line; exit EXIT_BUSY; the refusal costs start-up only."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text('{"id": "a", "found": false}\n')
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    img = tmp_path / "a.png"
    img.write_bytes(b"not really an image")
    args = {"calibrate": ["calibrate", str(img), "--out", str(out)],
            "synth": ["synth", "--n", "2", "--out", str(out)],
            "video": ["video", str(tmp_path / "v.mp4"), "--out", str(out)]}[command]  # fmt: skip
    p = _holder(out, 60)
    try:
        t0 = time.perf_counter()
        r = _cli(*args)
        seconds = time.perf_counter() - t0
        assert r.returncode == EXIT_BUSY, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and f"pid {p.pid}" in lines[0], r.stderr
        assert "Traceback" not in r.stderr
        assert seconds < 10  # ~0.5 s on an idle machine (interpreter start-up): no model is loaded first
        after = {q.name: q.read_bytes() for q in out.iterdir() if q.name != LOCK_NAME}
        assert after == before
        assert json.loads((out / LOCK_NAME).read_text())["pid"] == p.pid
    finally:
        p.kill()
        p.wait(10)


@pytest.mark.slow
def test_two_synth_runs_at_once_write_each_frame_once(tmp_path: Path) -> None:
    """Two real `pitchcal synth` processes on one --out: the one that comes second is refused, the first
    completes every frame."""
    out = tmp_path / "split"
    code = "from pitchcal.cli import main; main()"
    args = ["synth", "--n", "6", "--width", "96", "--height", "54", "--out", str(out)]
    first = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=ENV)  # fmt: skip
    deadline = time.time() + 60
    while not (out / LOCK_NAME).exists() and first.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    second = _cli(*args)
    assert first.wait(120) == 0
    if (out / "00005.json").exists() and second.returncode == 0:  # the first was done before the second began
        pytest.skip("the first run finished before the second started")
    assert second.returncode == EXIT_BUSY, second.stderr
    assert len(list(out.glob("*.jpg"))) == 6 and not (out / LOCK_NAME).exists()


def test_a_run_that_writes_nothing_leaves_no_folder(tmp_path: Path) -> None:
    """The lock made the folder: released with nothing written, the folder (and its new parents) go again."""
    out = tmp_path / "a" / "b"
    with OutputLock(out):
        assert out.is_dir()
    assert not (tmp_path / "a").exists()
    with OutputLock(out):
        (out / "results.jsonl").write_text("{}\n")
    assert (out / "results.jsonl").exists() and not (out / LOCK_NAME).exists()


def test_taking_the_lock_removes_a_killed_writers_temporary_files(tmp_path: Path) -> None:
    from pitchcal._io import temp_beside

    out = tmp_path / "out"
    orphans = [temp_beside(out / "cameras.jsonl"), temp_beside(out / "cameras" / "camera_1.json"),
               temp_beside(out / "overlay.mp4", suffix=".tmp.mp4"), temp_beside(out / "v.mp4", suffix=".faststart.tmp")]  # fmt: skip
    keep = [out / ".hidden", out / "results.jsonl", out / ".notes.tmp"]
    for k in keep:
        k.write_text("x")
    with OutputLock(out):
        assert not any(o.exists() for o in orphans) and all(k.exists() for k in keep)
