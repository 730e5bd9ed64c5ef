"""Kill-and-resume at scale: `pitchcal calibrate` on a folder of images and `pitchcal video` on a video, each
killed (SIGKILL) at random moments and resumed every time, against one uninterrupted run of the same command.

    PYTHONPATH=src .venv/bin/python bench/kill_resume.py [--images 200] [--frames 500] [--kills 20] [--seed 0]
        [--work /tmp/pitchcal-killresume] [--report bench/results/kill_resume.md]

The inputs are synthetic (made once under ``--work``): ``--images`` rendered frames (960x540 JPEG) and a
``--frames``-frame sequence of four shots (960x540 H.264). Both commands run as users run them (``python -m
pitchcal``, the shipped model, default settings; calibrate with ``--overlay`` so that pictures are checked too).

Each kill lands at a random moment: a fifth of them (at random) within the start-up (a delay uniform up to the
uninterrupted run's time to its first result: loading the model, taking the lock, reading what to resume), the
others once the run has written a result of its own, after a further delay uniform up to its share of
the work (the uninterrupted run's working time over the number of such kills): mid-batch, mid-write, between
batches, so that together they cover about a third of it; after the last kill one more run goes to the end. A kill
counts as "mid-run" when its run had written results (results.jsonl / raw.jsonl grew), "before a result"
otherwise, "after the end" when the run had finished. After every kill, what the killed run left is checked too:
each camera and picture file already written, and each whole line of results.jsonl / raw.jsonl, must equal the
uninterrupted run's (a line the kill cut is allowed: the next run trims it). The files compared, byte for byte:

- calibrate: every ``camera_<id>.json``, every overlay and minimap PNG, the last ``results.jsonl`` record of each id
  (without its ``timings``), ``summary.json`` without what says how the run went; no temporary file left;
- video: ``cameras.jsonl``, ``raw.jsonl``'s records by frame, ``summary.json`` without what says how the run went (``seconds``,
  ``frames_per_second``, ``frames_resumed``); no temporary file left.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

SRC = Path(__file__).resolve().parents[1] / "src"
ENV = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
STARTUP_SHARE = 0.2
"""The share of kills aimed at a run's start-up; the others land after the run's first result of its own."""
KILL_SPREAD = 0.6
"""A mid-run kill's delay after the run's first result is uniform up to this times the run's share of the work:
the kills then cover about a third of the run on average, so that each lands before the end (at 1.6, 6 of 20 came
after the run had finished, at 1.0 2 of 20 on the 200-image run)."""
THIS_RUN_KEYS = ("seconds", "frames_per_second", "frames_resumed", "timings", "processed_now", "resumed")
"""What says how a run went (its timings, what it computed now and what it resumed), not what it found."""


def make_images(folder: Path, n: int, seed: int) -> Path:
    """``n`` rendered synthetic frames as JPEGs (made once)."""
    import cv2

    from pitchcal.synth import render_frame

    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        p = folder / f"img{i:04d}.jpg"
        if not p.exists():
            cv2.imwrite(str(p), render_frame(seed, i).image)
    return folder


def make_video(folder: Path, frames: int, seed: int) -> Path:
    """A synthetic four-shot sequence of ``frames`` frames (made once)."""
    from pitchcal.synth.sequence import SequenceConfig, write_sequence

    if not (folder / "sequence.json").exists():
        seconds = frames / 25.0 / 4
        write_sequence(
            folder, seed, SequenceConfig(shots=4, shot_seconds=(seconds, seconds), annotations=False)
        )
    return folder / "sequence.mp4"


def lines_in(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except OSError:
        return 0


def run_once(cmd: list[str], log: Path | None = None, head: int = 0) -> tuple[float, float | None]:
    """Run ``cmd`` to the end: its wall time and, with ``log``, when the log first held more than ``head`` lines
    (the run's first result: what start-up costs)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first = None
    while p.poll() is None:
        if first is None and log is not None and lines_in(log) > head:
            first = time.perf_counter() - t0
        time.sleep(0.05)
    if p.returncode != 0:
        raise SystemExit(
            f"{' '.join(cmd)} exited {p.returncode}: {(p.stderr.read() if p.stderr else '')[-2000:]}"
        )
    return time.perf_counter() - t0, first


def kill_and_resume(cmd: list[str], log: Path, full_s: float, startup_s: float, kills: int,
                    rng: random.Random, consistent: Callable[[], list[str]]) -> dict:  # fmt: skip
    """``kills`` runs of ``cmd``, each SIGKILLed after a random delay (see the module docstring), then one to the
    end. Returns counts: killed before writing a result / after writing some, missed (the run had finished), and
    the kills after which ``consistent`` found a written file that differs from the uninterrupted run's."""
    counts: dict = {
        "killed_before_results": 0,
        "killed_mid_run": 0,
        "missed": 0,
        "inconsistent_after_kill": [],
    }
    working = max(full_s - startup_s, 0.1)
    for _ in range(kills):
        before = lines_in(log)
        p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if rng.random() < STARTUP_SHARE:  # in start-up: loading, the lock, the resume scan
            deadline = time.perf_counter() + rng.uniform(0.0, startup_s)
        else:  # once the run has written a result of its own, within its share of the work
            while p.poll() is None and lines_in(log) <= before:
                time.sleep(0.02)
            deadline = time.perf_counter() + rng.uniform(
                0.0, KILL_SPREAD * working / (kills * (1 - STARTUP_SHARE))
            )
        try:
            p.wait(max(deadline - time.perf_counter(), 0.0))
            counts["missed"] += 1
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            counts["killed_mid_run" if lines_in(log) > before else "killed_before_results"] += 1
        if bad := consistent():
            counts["inconsistent_after_kill"].append(bad[:3])
    counts["final_run_s"] = round(run_once(cmd)[0], 1)
    return counts


def hidden_left(out: Path) -> list[str]:
    """Temporary files (dot files) left behind, the lock file aside."""
    return sorted(p.name for p in out.rglob(".*") if p.name != ".pitchcal.lock")


def without_run_keys(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in THIS_RUN_KEYS}


def last_records(path: Path) -> dict[str, dict]:
    recs: dict[str, dict] = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)  # every line whole: a cut line would raise here
        if "id" in r:
            recs[str(r["id"])] = without_run_keys(r)
    return recs


def complete_lines(path: Path) -> list[dict]:
    """The whole lines of a log a kill may have cut (its last line may be partial: the next run trims it)."""
    if not path.exists():
        return []
    text = path.read_text()
    return [json.loads(line) for line in text[: text.rfind("\n") + 1].splitlines()]


def calibrate_so_far(a: Path, b: Path) -> list[str]:
    """What a killed calibrate run left in ``b`` that differs from the uninterrupted run ``a``: a camera or picture
    file not byte-identical, a whole results.jsonl line unlike ``a``'s record of that id."""
    bad = [f.name for f in b.iterdir() if (f.name.startswith("camera_") or f.suffix == ".png")
           and (not (a / f.name).exists() or (a / f.name).read_bytes() != f.read_bytes())]  # fmt: skip
    final = last_records(a / "results.jsonl")
    bad += [f"record {r['id']}" for r in map(without_run_keys, complete_lines(b / "results.jsonl"))
            if final.get(str(r["id"])) != r]  # fmt: skip
    return bad


def video_so_far(a: Path, b: Path) -> list[str]:
    """The same for a killed video run: raw.jsonl's whole lines against the uninterrupted run's; cameras.jsonl, when
    there, byte-identical."""
    final = {r.get("index", "meta"): r for r in complete_lines(a / "raw.jsonl")}
    bad = [f"raw {r.get('index', 'meta')}" for r in complete_lines(b / "raw.jsonl")
           if final.get(r.get("index", "meta")) != r]  # fmt: skip
    if (b / "cameras.jsonl").exists() and (b / "cameras.jsonl").read_bytes() != (
        a / "cameras.jsonl"
    ).read_bytes():
        bad.append("cameras.jsonl")
    return bad


def compare_calibrate(a: Path, b: Path) -> dict:
    files = sorted(p.name for p in a.iterdir() if p.name.startswith("camera_") or p.suffix == ".png")
    other = sorted(p.name for p in b.iterdir() if p.name.startswith("camera_") or p.suffix == ".png")
    same_files = files == other and all((a / f).read_bytes() == (b / f).read_bytes() for f in files)
    ra, rb = last_records(a / "results.jsonl"), last_records(b / "results.jsonl")
    sa, sb = (without_run_keys(json.loads((d / "summary.json").read_text())) for d in (a, b))
    return {"files": len(files), "cameras": sum(f.startswith("camera_") for f in files), "files_identical": same_files,
            "records": len(ra), "records_identical": ra == rb, "summary_identical": sa == sb,
            "temporary_left": hidden_left(b)}  # fmt: skip


def compare_video(a: Path, b: Path) -> dict:
    def raw(d: Path) -> dict:
        return {
            r.get("index", "meta"): r for r in map(json.loads, (d / "raw.jsonl").read_text().splitlines())
        }

    sa, sb = (without_run_keys(json.loads((d / "summary.json").read_text())) for d in (a, b))
    cams = (a / "cameras.jsonl").read_text().splitlines()
    return {"cameras_lines": len(cams), "cameras_identical": (a / "cameras.jsonl").read_bytes()
            == (b / "cameras.jsonl").read_bytes(), "raw_identical": raw(a) == raw(b),
            "summary_identical": sa == sb, "frames": sa.get("frames_processed"), "temporary_left": hidden_left(b)}  # fmt: skip


def trial(name: str, cmd: Callable[[Path], list[str]], log: str, head: int, work: Path, kills: int,
          rng: random.Random, compare: Callable[[Path, Path], dict],
          so_far: Callable[[Path, Path], list[str]]) -> dict:  # fmt: skip
    """One uninterrupted run, then the killed and resumed one, compared."""
    full, resumed = work / f"{name}-full", work / f"{name}-resumed"
    for d in (full, resumed):
        shutil.rmtree(d, ignore_errors=True)
    full_s, first = run_once(cmd(full), full / log, head)
    counts = kill_and_resume(cmd(resumed), resumed / log, full_s, first or 0.0, kills, rng,
                             lambda: so_far(full, resumed) if resumed.is_dir() else [])  # fmt: skip
    s = json.loads((resumed / "summary.json").read_text())
    counts["left_for_final_run"] = s.get(
        "processed_now", s.get("frames_processed", 0) - s.get("frames_resumed", 0)
    )
    return {"name": name, "uninterrupted_s": round(full_s, 1), "first_result_s": round(first or 0.0, 1), **counts,
            **compare(full, resumed)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", choices=("calibrate", "video"), default=None)
    ap.add_argument("--work", type=Path, default=Path("/tmp/pitchcal-killresume"))
    ap.add_argument("--report", type=Path, default=None)
    args = ap.parse_args()

    # one stream per run, so that --only gives each the kills of the full bench (seed 0 made the first 20
    # draws of one shared stream all mid-run kills: none in the 200-image run's start-up)
    def rng(name: str) -> random.Random:
        return random.Random(f"{args.seed}:{name}")

    rows = []
    py = [sys.executable, "-m", "pitchcal"]
    if args.only in (None, "calibrate"):
        images = make_images(args.work / f"images{args.images}", args.images, 900 + args.seed)
        rows.append(trial("calibrate", lambda o: [*py, "calibrate", str(images), "--overlay", "--out", str(o)],
                          "results.jsonl", 0, args.work, args.kills, rng("calibrate"), compare_calibrate, calibrate_so_far))  # fmt: skip
        print(json.dumps(rows[-1]), flush=True)
    if args.only in (None, "video"):
        video = make_video(args.work / f"video{args.frames}", args.frames, 40 + args.seed)
        rows.append(trial("video", lambda o: [*py, "video", str(video), "--out", str(o)],
                          "raw.jsonl", 1, args.work, args.kills, rng("video"), compare_video, video_so_far))  # fmt: skip
        print(json.dumps(rows[-1]), flush=True)
    lines = [
        "# Kill-and-resume at scale",
        "",
        f"`bench/kill_resume.py --images {args.images} --frames {args.frames} --kills {args.kills} --seed "
        f"{args.seed}` (see its docstring: synthetic inputs, the shipped model, default settings, SIGKILL after "
        "random delays, each run resuming the last; files compared byte for byte with one uninterrupted run).",
        "",
        "| run | uninterrupted s (first result) | kills before a result | kills mid-run | kills after the end | "
        "left for the last run | files differing after a kill | identical at the end | temporary files left |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        same = all(v for k, v in r.items() if k.endswith("_identical"))
        what = (f"{r['cameras']} cameras, {r['files']} files, {r['records']} records" if r["name"] == "calibrate"
                else f"{r['frames']} frames, {r['cameras_lines']} cameras.jsonl lines")  # fmt: skip
        lines.append(f"| {r['name']} ({what}) | {r['uninterrupted_s']} ({r['first_result_s']}) | "
                     f"{r['killed_before_results']} | {r['killed_mid_run']} | {r['missed']} | "
                     f"{r['left_for_final_run']} | {len(r['inconsistent_after_kill'])} of {args.kills} kills | "
                     f"{'yes' if same else 'NO'} | {len(r['temporary_left'])} |")  # fmt: skip
    emit(lines, args.report)
    if not all(
        all(v for k, v in r.items() if k.endswith("_identical"))
        and not r["temporary_left"]
        and not r["inconsistent_after_kill"]
        for r in rows
    ):
        raise SystemExit(1)


if __name__ == "__main__":
    main()
